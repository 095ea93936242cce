"""The diffusion models' layers as the modules compute them: the reference form of a layer set.

A layer set is how the U-Net (models/unet.py) and the regime encoder (models/encoder.py) run their modules, with the
same weights: this one calls them as they are; the accelerated forms (aermani.accel.layers, chosen by
model.config.train_path) compute the same function faster. Every form has these members:

    channel_axis, time_axis   where a sequence's channels and steps lie between layers (here (B, C, T))
    enter(x)                  (B, T, C) input -> the form's layout
    features(net, k, cond)    the U-Net's (time, condition) features
    block(b, h, t, c)         one FiLM residual block
    down(conv, h), up(conv, h), exit(net, h)   the U-Net's resampling convolutions and its output head
    causal_conv_tanh(conv, norm, h, pad)       one encoder layer: tanh(norm(conv(h))) with `pad` zeros on the left
    mlp_act(mlp, h)           a GPT-2 block's MLP activation (the lean engine's training loss, models/gpt2.py)
"""

from __future__ import annotations

import torch
import torch.nn.functional as F


class ReferenceLayers:
    """The modules as they are, channel-major (B, C, T) inside."""

    channel_axis, time_axis = 1, -1

    @staticmethod
    def enter(x):
        return x.transpose(1, 2)

    @staticmethod
    def features(net, k, cond):
        return net.time_features(k), net.cond_features(cond)

    @staticmethod
    def block(b, h, t_feat, c_feat):
        return b(h, t_feat, c_feat)

    @staticmethod
    def down(conv, h):
        return conv(h)

    @staticmethod
    def up(conv, h):
        return conv(h)

    @staticmethod
    def exit(net, h):
        return net.out(net.final(h)).transpose(1, 2)

    @staticmethod
    def causal_conv_tanh(conv, norm, h, pad: int):
        return torch.tanh(norm(conv(F.pad(h, (pad, 0)))))

    @staticmethod
    def mlp_act(mlp, h):
        return mlp.act(h)
