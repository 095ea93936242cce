"""Data at scale: flights written as parts and memory-mapped back, block-wise normalization and frames, the
linear fit streamed over blocks of windows; the 10x protocol end to end (slow)."""

from __future__ import annotations

import io
import zipfile

import numpy as np
import pytest
import torch

from aermani.data import datamodule as dm_module
from aermani.data import store
from aermani.data.datamodule import FlightDataModule
from aermani.data.normalization import Normalizer
from aermani.data.store import DatasetError, load_dataset, write_dataset
from aermani.data.windows import frame_array, frame_rows
from aermani.models.base import WindowSpec
from aermani.models.linear import LinearResidual
from aermani.models.linear_config import LinearConfig
from aermani.vehicle import arm_vehicle
from tests.test_data import SPEC, cfg, synthetic

ARM = arm_vehicle()


def _split(arrays: dict, cuts: list[int]) -> list[dict]:
    edges = [0, *cuts, len(arrays["t"])]
    return [{k: v[a:b] for k, v in arrays.items()} for a, b in zip(edges[:-1], edges[1:])]


def _meta() -> dict:
    return {"schema": store.DATA_SCHEMA, "vehicle": ARM.as_dict()}


def test_parts_write_the_bytes_of_the_whole_and_load_as_read_only_maps(tmp_path):
    c = {**cfg(tmp_path), "seed": 0, "log_hz": 100, "derivative": {"method": "savgol"}}
    train, val, _ = synthetic(c)
    write_dataset(tmp_path / "whole", train, val, _meta())
    write_dataset(tmp_path / "parts", _split(train, [700, 2000, 2001]), [val], _meta())
    for f in ("train.npz", "validation.npz"):
        assert (tmp_path / "whole" / f).read_bytes() == (tmp_path / "parts" / f).read_bytes()
    # one part is what numpy's own writer gives for each member
    with zipfile.ZipFile(tmp_path / "whole" / "train.npz") as zf:
        buf = io.BytesIO()
        np.lib.format.write_array(buf, np.ascontiguousarray(train["chi"]), allow_pickle=False)
        assert zf.read("chi.npy") == buf.getvalue()
    ds = load_dataset(tmp_path / "parts")
    assert isinstance(ds.train["chi"], np.memmap) and not ds.train["chi"].flags.writeable
    for k, v in train.items():
        np.testing.assert_array_equal(ds.train[k], v)
    assert store.content_key(ds) == store.content_key(load_dataset(tmp_path / "whole"))


def test_parts_out_of_segment_order_or_with_other_fields_are_refused(tmp_path):
    c = {**cfg(tmp_path), "seed": 0, "log_hz": 100, "derivative": {"method": "savgol"}}
    train, val, _ = synthetic(c)
    a, b = _split(train, [1000])
    with pytest.raises(DatasetError, match="train.npz: field 'segment' must be non-decreasing"):
        write_dataset(tmp_path / "x", [b, a], [val], _meta())
    with pytest.raises(DatasetError, match=r"train.npz: part 1 holds fields"):
        write_dataset(tmp_path / "y", [a, {**b, "vbat": np.full(len(b["t"]), 16.0)}], [val], _meta())
    assert not (tmp_path / "x").exists() and not (tmp_path / "y").exists()


def test_normalizer_one_block_is_fit_and_several_blocks_agree():
    rng = np.random.default_rng(0)
    F, H = rng.normal(3.0, 2.0, (5000, 24)), rng.normal(-1.0, 0.5, (5000, 8))
    ref = Normalizer.fit(F, H).to_dict()
    assert Normalizer.fit_blocks([F], [H]).to_dict() == ref
    cut = [0, 7, 1500, 1500, 5000]
    many = Normalizer.fit_blocks((F[a:b] for a, b in zip(cut[:-1], cut[1:])),
                                 (H[a:b] for a, b in zip(cut[:-1], cut[1:]))).to_dict()
    for k in ref:
        np.testing.assert_allclose(many[k], ref[k], rtol=1e-6)


def test_frame_rows_are_frame_array_rows():
    rng = np.random.default_rng(1)
    a = {k: rng.standard_normal((50, 8)) for k in ("chi", "chi_dot", "tau")} | {"vbat": rng.standard_normal(50)}
    full = frame_array(a, ("vbat",))
    for rows in (slice(0, 50), slice(0, 7), slice(13, 29), slice(49, 50), slice(20, 20), slice(3, 40, 4)):
        np.testing.assert_array_equal(frame_rows(a, rows, ("vbat",)), full[rows])
    idx = np.array([[0, 1, 2], [30, 31, 32], [5, 0, 49]])
    np.testing.assert_array_equal(frame_rows(a, idx.ravel(), ("vbat",)), full[idx.ravel()])


def test_datamodule_in_blocks_serves_the_one_block_batches(tmp_path, monkeypatch):
    c = cfg(tmp_path)
    one = FlightDataModule(c, SPEC, generator=synthetic)
    one.setup()
    monkeypatch.setattr(dm_module, "BLOCK_ROWS", 333)  # 4000 samples: 13 blocks
    many = FlightDataModule(c, SPEC, generator=synthetic)
    many.setup()
    for k, v in one.normalizer.to_dict().items():
        np.testing.assert_allclose(many.normalizer.to_dict()[k], v, rtol=1e-6)
    same = Normalizer.from_dict(one.normalizer.to_dict())
    many.normalizer = same  # the same statistics: the blocks give the same normalized arrays
    many._ready = False
    monkeypatch.setattr(dm_module.Normalizer, "fit_blocks", classmethod(lambda cls, f, h: same))
    many.setup()
    for k in ("F_n", "H_n", "T_n"):
        assert torch.equal(getattr(many, k), getattr(one, k)), k
    frames, H, tau = one.prepare_subset(500, with_tau=True)
    blocks = list(one.prepare_blocks(500, 77))
    assert [len(b[0]) for b in blocks] == [77] * 6 + [38]
    for whole, part in zip((frames, H, tau), zip(*blocks)):
        assert torch.equal(torch.cat(part), whole)
    with pytest.raises(ValueError, match="prepare_blocks needs block >= 1, got 0"):
        next(one.prepare_blocks(500, 0))


def _old_ridge(x, y, alpha):
    """The one-shot fit before streaming (centre, Gram, solve), the reference of the one-block path."""
    xm, ym = x.mean(0), y.mean(0)
    xc, yc = x - xm, y - ym
    n = float(len(x))
    gram = xc.T @ xc / n
    if alpha > 0:
        w = torch.linalg.solve(gram + alpha * torch.eye(len(gram), dtype=gram.dtype), xc.T @ yc / n)
    else:
        w = torch.linalg.lstsq(xc, yc).solution
    return w, ym - xm @ w


def _windows(n: int, spec: WindowSpec, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    frames = torch.randn(n, spec.history + 1, spec.frame_dim, generator=g)
    H = frames[:, -1, :spec.h_dim].unsqueeze(1).repeat(1, spec.horizon, 1) * 0.5
    H = H + 0.1 * torch.randn(H.shape, generator=g)
    tau = torch.randn(n, spec.horizon, spec.h_dim, generator=g)
    return frames, H + 0.3 * tau, tau


@pytest.mark.parametrize("inputs", ["frame", "window"])
@pytest.mark.parametrize("alpha", [1e-4, 0.0])
@pytest.mark.parametrize("residual", ["plain", "affine"])
def test_linear_fit_streamed_in_blocks_is_the_one_shot_fit(inputs, alpha, residual):
    spec = WindowSpec(history=3, horizon=2, **ARM.window_dims())
    frames, H, tau = _windows(900, spec)
    conf = LinearConfig(inputs=inputs, alpha=alpha, residual=residual)
    one = LinearResidual(spec, conf)
    one.prepare(frames, H, 900, **({"tau": tau} if residual == "affine" else {}))
    if residual == "plain":  # one block: exactly the fit before streaming
        w, b = _old_ridge(one.features(frames).double(), H.flatten(1).double(), alpha)
        assert torch.equal(one.weight, w.float()) and torch.equal(one.bias, b.float())
    many = LinearResidual(spec, conf)
    cuts = list(range(0, 900, 128)) + [900]
    many.prepare_blocks(lambda: iter([(frames[a:b], H[a:b], tau[a:b]) for a, b in zip(cuts[:-1], cuts[1:])]), 900)
    for k, v in one.state_dict().items():
        torch.testing.assert_close(many.state_dict()[k], v, rtol=1e-5, atol=1e-6)


def test_linear_fit_block_refused():
    with pytest.raises(ValueError, match="fit_block must be a whole number of windows >= 1, got 0"):
        LinearConfig(fit_block=0)


@pytest.mark.slow
def test_ten_times_the_protocol_generates_trains_and_fits_the_closed_form_models(tmp_path, one_thread):
    """data.flight_s = 10 x 300 s: flown by the workers, memory-mapped back, a few steps of the default model, and
    the closed-form fits by their stated rules (linear: every window, streamed; SysID, GP: their prepare_windows)."""
    import lightning as L
    from omegaconf import OmegaConf

    from aermani.training.run import build_module
    from conftest import compose_config

    over = ["data.flight_s=3000", f"data.root={tmp_path / 'ds'}"]
    cfg = compose_config("train", over)
    dm = FlightDataModule(OmegaConf.to_container(cfg.data, resolve=True),
                          {"history": int(cfg.window.history), "horizon": int(cfg.window.horizon)})
    dm.setup()
    tr = dm.dataset.train
    assert len(tr["t"]) == 3 * 300_000 and isinstance(tr["chi"], np.memmap)
    assert [f["duration_s"] for f in dm.dataset.meta["flights"] if f["split"] == "train"] == [3000.0] * 3
    assert np.all(np.diff(np.asarray(tr["segment"])) >= 0) and int(tr["segment"][-1]) + 1 == 3 * 300
    fitted = {}
    for name in ("regime_diffusion", "linear", "sysid", "gp"):
        module = build_module(compose_config("train", [*over, f"model={name}"]), dm.spec)
        trainer = L.Trainer(accelerator="cpu", devices=1, max_steps=3, limit_train_batches=3, max_epochs=1,
                            limit_val_batches=0, logger=False, enable_checkpointing=False, enable_progress_bar=False,
                            enable_model_summary=False)
        trainer.fit(module, datamodule=dm)
        assert bool(module.prepared), name
        fitted[name] = module
    assert fitted["regime_diffusion"].trainer.global_step == 3
    # linear: every one of the ~0.72M windows (prepare_windows 1e6), streamed in fit_block blocks, is the one-shot fit
    lin = fitted["linear"].model
    assert dm.num_train_windows > lin.config["fit_block"]
    frames, H = dm.prepare_subset(fitted["linear"].hparams.prepare_windows)
    assert len(frames) == dm.num_train_windows
    one = LinearResidual(lin.spec, LinearConfig(**{**lin.config, "fit_block": len(frames)}))
    one.prepare(frames, H, len(frames))
    torch.testing.assert_close(lin.weight, one.weight, rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(lin.bias, one.bias, rtol=1e-5, atol=1e-6)
    assert torch.count_nonzero(fitted["sysid"].model.coef) > 0
    assert torch.isfinite(fitted["gp"].model.gp.whitened.inducing_points).all()
