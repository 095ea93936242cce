"""OnlinePredictor guards: the frame-input clip and the H_hat output clip (closed-loop safety options)."""

import numpy as np
import pytest
import torch

from aermani.data.normalization import Normalizer
from aermani.models.base import WindowSpec, build_model
from aermani.runtime.artifact import save_artifact
from aermani.runtime.online import OnlinePredictor
from aermani.vehicle import arm_vehicle

ARM = arm_vehicle()

SPEC = WindowSpec(history=10, horizon=8, **ARM.window_dims())


@pytest.fixture(scope="module")
def ckpt(tmp_path_factory):
    torch.manual_seed(0)
    g = torch.Generator().manual_seed(1)
    norm = Normalizer(torch.randn(24, generator=g), 1 + torch.rand(24, generator=g),
                      torch.randn(8, generator=g), 1 + torch.rand(8, generator=g))
    path = tmp_path_factory.mktemp("art") / "predictor"
    save_artifact(path, build_model("mlp", SPEC), norm, SPEC, {"trained_steps": 1})
    return path, norm


def _fill(p, frame):
    p.reset()
    for _ in range(p.window):
        p.push(frame[:8], frame[8:16], frame[16:])
    return p.estimate()


def test_frame_clip_makes_far_inputs_equal_to_the_clip_edge(ckpt):
    path, norm = ckpt
    mean, std = norm.frame_mean.numpy().astype(np.float64), norm.frame_std.numpy().astype(np.float64)
    p = OnlinePredictor(path, clip_frames_std=2.0)
    far = _fill(p, mean + 50.0 * std)
    edge = _fill(p, mean + 2.0 * std)
    np.testing.assert_allclose(far, edge, rtol=1e-5, atol=1e-5)
    free = _fill(OnlinePredictor(path), mean + 50.0 * std)
    assert not np.allclose(free, edge, atol=1e-3)  # without the guard the model extrapolates


def test_h_clip_bounds_the_estimate_to_the_training_range(ckpt):
    path, norm = ckpt
    p = OnlinePredictor(path, clip_h_std=0.01)
    mean, std = norm.frame_mean.numpy().astype(np.float64), norm.frame_std.numpy().astype(np.float64)
    H = _fill(p, mean + 30.0 * std)
    hm, hs = norm.h_mean.numpy(), norm.h_std.numpy()
    assert np.all(np.abs(H - hm) <= 0.01 * hs + 1e-5)
    with pytest.raises(ValueError, match="clip_h_std"):
        OnlinePredictor(path, clip_h_std=0.0)
    with pytest.raises(ValueError, match="clip_frames_std"):
        OnlinePredictor(path, clip_frames_std=-1.0)
