"""GPT-2 baseline (Decision-Transformer style, Chen et al. 2021): a causal transformer over the
history window, autoregressive over the horizon.

Tokens: each of the L+1 frames is linearly embedded to one token (GPT-2 adds its learned
positional embedding). The output at the last frame token predicts H_t.
Horizon tokens: future states are unknown when H_t is predicted, so the token for horizon step
k >= 1 is  frame_embed(last frame) + h_embed(H_{t+k-1}) : the current frame's features with the
previous residual fed back; its output predicts H_{t+k}. Training uses teacher forcing (true H),
inference feeds back its own predictions.

The GPT2Model is always built from a GPT2Config: no pretrained weights, nothing downloaded.
"""

from __future__ import annotations

import torch
from torch import nn
from transformers import GPT2Config, GPT2Model

from aermani.models.base import ResidualModel, WindowSpec
from aermani.models.gpt2_config import GPT2ResidualConfig

class GPT2Residual(ResidualModel):
    name = "gpt2"
    use_ema = True

    def __init__(self, spec: WindowSpec, config: GPT2ResidualConfig | None = None):
        config = config or GPT2ResidualConfig()
        super().__init__(spec, config)
        n_layer, n_embd, n_head = config.n_layer, config.n_embd, config.n_head
        dropout, attn_implementation = config.dropout, config.attn_implementation
        cfg = GPT2Config(
            vocab_size=1, bos_token_id=0, eos_token_id=0,  # tokens come in as embeddings; wte is unused
            n_positions=spec.history + spec.horizon, n_embd=int(n_embd), n_layer=int(n_layer),
            n_head=int(n_head), n_inner=4 * int(n_embd),
            resid_pdrop=float(dropout), embd_pdrop=float(dropout), attn_pdrop=float(dropout),
            use_cache=False, attn_implementation=attn_implementation,
            # GPT-2's tanh-approximate GELU as torch's one fused kernel; "gelu_new" spells the same formula in
            # about ten elementwise passes. Same loss, gradients to float32 rounding, 1.3x a CPU training step.
            activation_function="gelu_pytorch_tanh",
        )
        self.transformer = GPT2Model(cfg)
        self.frame_embed = nn.Linear(spec.frame_dim, int(n_embd))
        self.h_embed = nn.Linear(spec.h_dim, int(n_embd))
        self.head = nn.Linear(int(n_embd), spec.h_dim)

    def tokens(self, frames: torch.Tensor, H_prev: torch.Tensor | None) -> torch.Tensor:
        """(B, L+1 [+K], n_embd): frame tokens, then one token per fed-back residual H_prev (B, K, 8)."""
        tok = self.frame_embed(frames)
        if H_prev is None or H_prev.shape[1] == 0:
            return tok
        extra = tok[:, -1:] + self.h_embed(H_prev)
        return torch.cat([tok, extra], dim=1)

    def hidden(self, frames: torch.Tensor, H_prev: torch.Tensor | None = None) -> torch.Tensor:
        return self.transformer(inputs_embeds=self.tokens(frames, H_prev)).last_hidden_state

    def _teacher_forced(self, frames: torch.Tensor, H: torch.Tensor) -> torch.Tensor:
        """All S predictions in one causal pass: output at token L+k predicts H_{t+k}."""
        h = self.hidden(frames, H[:, :-1])
        return self.head(h[:, frames.shape[1] - 1:])

    def loss(self, frames: torch.Tensor, H: torch.Tensor) -> dict[str, torch.Tensor]:
        mse = torch.mean((self._teacher_forced(frames, H) - H) ** 2)
        return {"loss": mse, "mse": mse.detach()}

    def predict(self, frames: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
        preds: list[torch.Tensor] = []
        for _ in range(self.spec.horizon):  # S <= ~10 tokens: recomputing is cheaper than a KV cache's bookkeeping
            H_prev = torch.stack(preds, 1) if preds else None
            preds.append(self.head(self.hidden(frames, H_prev)[:, -1]))
        return torch.stack(preds, 1)
