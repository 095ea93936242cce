"""The model contract (models/base.py, docs/design.md §6), checked for every registered model.

A model whose module does not exist yet is skipped; once the module exists it must import and pass.
"""

from __future__ import annotations

import importlib.util
import io
import json

import pytest
import torch

from aermani.models.base import MODEL_REGISTRY, ResidualModel, WindowSpec, build_model, model_class
from aermani.vehicle import arm_vehicle

ARM = arm_vehicle()

SPEC = WindowSpec(**ARM.window_dims())  # the defaults L=10, S=8: architectures may rely on them (e.g. U-Net strides)
B = 16


pytestmark = pytest.mark.usefixtures("one_thread")

# Small but real configurations; models not listed use their defaults.
SMALL = {
    "mlp": {"hidden": [32, 32]},
    "gp": {"num_inducing": 16},
    "gpt2": {"n_layer": 1, "n_embd": 32, "n_head": 2},
    "sysid": {"degree": 2},
}


def _cls(name: str) -> type[ResidualModel]:
    module = MODEL_REGISTRY[name].split(":")[0]
    if importlib.util.find_spec(module) is None:
        pytest.skip(f"{module} not written yet")
    return model_class(name)  # exists: any import error is a real failure


def _data(n: int = B, seed: int = 0):
    """Windows whose H is a smooth function of the current frame, so every model can learn it."""
    g = torch.Generator().manual_seed(seed)
    frames = torch.randn(n, SPEC.history + 1, SPEC.frame_dim, generator=g)
    x = frames[:, -1]
    A = torch.randn(SPEC.frame_dim, SPEC.h_dim, generator=torch.Generator().manual_seed(99)) / 5
    h = x @ A + 0.3 * torch.tanh(x[:, :SPEC.h_dim])
    H = h.unsqueeze(1).repeat(1, SPEC.horizon, 1) + 0.01 * torch.randn(n, SPEC.horizon, SPEC.h_dim, generator=g)
    return frames, H


def _built(name: str):
    _cls(name)
    torch.manual_seed(0)
    model = build_model(name, SPEC, **SMALL.get(name, {}))
    frames, H = _data()
    model.prepare(frames, H, num_train=1000)
    return model, frames, H


def _loss_at(model, frames, H):
    torch.manual_seed(123)  # same noise draws for stochastic objectives (diffusion)
    return model.loss(frames, H)["loss"]


NAMES = sorted(MODEL_REGISTRY)


@pytest.mark.parametrize("name", NAMES)
def test_flags_and_config_json(name):
    cls = _cls(name)
    assert issubclass(cls, ResidualModel) and cls.name == name
    for flag in ("probabilistic", "trainable", "use_ema"):
        assert isinstance(getattr(cls, flag), bool)
    model = build_model(name, SPEC, **SMALL.get(name, {}))
    json.dumps(model.config)  # must not raise
    for k, v in SMALL.get(name, {}).items():
        assert model.config[k] == v


@pytest.mark.parametrize("name", NAMES)
def test_rebuild_from_config_has_same_architecture(name):
    model, _, _ = _built(name)
    again = build_model(name, SPEC, **json.loads(json.dumps(model.config)))
    a, b = model.state_dict(), again.state_dict()
    assert list(a) == list(b)
    assert all(a[k].shape == b[k].shape and a[k].dtype == b[k].dtype for k in a)


@pytest.mark.parametrize("name", NAMES)
def test_training_step_or_fit(name):
    model, frames, H = _built(name)
    model.train()
    before = _loss_at(model, frames, H)
    assert before.ndim == 0 and torch.isfinite(before)
    if model.trainable:
        params = [p for p in model.parameters() if p.requires_grad]
        assert params
        opt = torch.optim.Adam(params, lr=1e-3)
        for _ in range(5):
            loss = _loss_at(model, frames, H)
            opt.zero_grad()
            loss.backward()
            opt.step()
        after = _loss_at(model, frames, H)
        assert after.item() < before.item()
    else:
        assert not any(p.requires_grad for p in model.parameters())
        model.eval()
        with torch.no_grad():
            mse = torch.mean((model.predict(frames) - H) ** 2)
        assert mse < 0.5 * torch.mean(H**2)  # the closed-form fit in prepare() explains the data


@pytest.mark.parametrize("name", NAMES)
def test_predict_and_sample_shapes(name):
    model, frames, _ = _built(name)
    model.eval()
    with torch.no_grad():
        p = model.predict(frames, torch.Generator().manual_seed(0))
        s = model.sample(frames, 3, torch.Generator().manual_seed(0))
        std = model.predictive_std(frames)
    assert p.shape == (B, SPEC.horizon, SPEC.h_dim) and torch.isfinite(p).all()
    assert s.shape == (3, B, SPEC.horizon, SPEC.h_dim) and torch.isfinite(s).all()
    if model.probabilistic:
        assert not torch.allclose(s[0], s[1])  # draws differ
    if std is not None:
        assert std.shape == p.shape and (std > 0).all()


@pytest.mark.parametrize("name", NAMES)
def test_state_dict_round_trip(name):
    model, frames, H = _built(name)
    if model.trainable:  # move off the initialization so the round trip carries trained values
        opt = torch.optim.Adam(model.parameters(), lr=1e-2)
        loss = _loss_at(model, frames, H)
        opt.zero_grad()
        loss.backward()
        opt.step()
    buf = io.BytesIO()
    torch.save(model.state_dict(), buf)
    buf.seek(0)
    fresh = build_model(name, SPEC, **json.loads(json.dumps(model.config)))
    fresh.load_state_dict(torch.load(buf, weights_only=True))
    model.eval()
    fresh.eval()
    with torch.no_grad():
        out = [(m.predict(frames, torch.Generator().manual_seed(5)),
                m.sample(frames, 2, torch.Generator().manual_seed(7)))
               for m in (model, fresh)]
    torch.testing.assert_close(out[0][0], out[1][0], rtol=0, atol=0)
    torch.testing.assert_close(out[0][1], out[1][1], rtol=0, atol=0)
