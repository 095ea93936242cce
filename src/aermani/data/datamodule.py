"""LightningDataModule over flight windows (docs/design.md §4).

- Split: by segment. The training file's segment ids are permuted with ``split_seed`` (default: the
  data seed) and ``val_fraction`` of them (at least one when > 0) are held out, so overlapping
  windows never straddle train/val. A source that names its own held-out segments (dataset meta
  ``heldout_segments``: the NanoBench split's validation flights, whole) replaces that draw.
- Normalization: Normalizer.fit on the per-sample frames and H covered by *training* windows only, in blocks of
  store.BLOCK_ROWS samples (Normalizer.fit_blocks: one block at the paper's size), from the memory-mapped arrays.
- Batches: frames and H of every sample are normalized once into float32 tensors; a window batch is
  one fancy-index gather (ends[:, None] + offsets). The DataLoader gets a BatchSampler and
  batch_size=None, so the Dataset's __getitem__ receives the whole index batch.
- Widths: the data config's vehicle (``data.vehicle``) fixes them; a spec given without frame_dim/h_dim takes
  them from it, and a dataset of another vehicle than the spec's widths is refused in setup().
- Commands: every batch also holds ``tau``, the logged tau_t..tau_{t+S-1} normalized like the frames' tau_{j-1}
  (a control-affine residual's target-side input, models/residual_form.py; no model sees it as an input).
- Validation flight: ``validation_flight_windows()`` returns the windows of the held-out 100 g
  flight in physical units; if the dataset has none (CSV without validation_path), the held-out
  segments' windows are returned instead (``validation_source`` tells which).
"""

from __future__ import annotations

import numpy as np
import torch
from torch.utils.data import BatchSampler, DataLoader, Dataset, RandomSampler, SequentialSampler

try:
    import lightning as L

    _Base = L.LightningDataModule
except ImportError:  # pragma: no cover
    _Base = object

from aermani.conventions import DATA_SCHEMA, to_plain
from aermani.data import config as dcfg
from aermani.data.normalization import Normalizer
from aermani.data.store import BLOCK_ROWS, content_key, release_pages
from aermani.data.windows import covered_mask, frame_rows, gather_tau, gather_windows, split_windows, window_starts
from aermani.errors import UserError
from aermani.vehicle import vehicle_from_config


class WindowBatches(Dataset):
    """Window batches gathered from pre-normalized per-sample float32 arrays; index = a list of
    window ids. The gather is numpy fancy indexing on the tensors' shared memory, faster than torch
    advanced indexing (docs/decisions.md, "Window gather in numpy, in-process")."""

    def __init__(self, F: torch.Tensor, H: torch.Tensor, ends: np.ndarray, L: int, S: int,
                 T: torch.Tensor | None = None):
        self.F, self.H = F.numpy(), H.numpy()
        self.T = None if T is None else T.numpy()  # per-sample normalized tau_j: the batches' "tau"
        self.ends = np.asarray(ends, dtype=np.int64)
        self.f_off = np.arange(-L, 1)
        self.h_off = np.arange(S)

    def __len__(self) -> int:
        return len(self.ends)

    def __getitem__(self, idx) -> dict:
        t = self.ends[np.asarray(idx, dtype=np.int64)]
        batch = {"frames": torch.from_numpy(self.F[t[:, None] + self.f_off]),
                 "H": torch.from_numpy(self.H[t[:, None] + self.h_off])}
        if self.T is not None:
            batch["tau"] = torch.from_numpy(self.T[t[:, None] + self.h_off])
        return batch


def evenly_spaced(ends: np.ndarray, n: int | None) -> np.ndarray:
    """n windows spread evenly over all of `ends` (every segment and payload represented), all if n is None
    or at least len(ends). The same n gives the same windows at every validation."""
    if n is None or int(n) >= len(ends):
        return ends
    if int(n) < 1:
        raise ValueError(f"val_windows must be >= 1 or null (all), got {n}")
    return ends[np.linspace(0, len(ends) - 1, int(n)).round().astype(np.int64)]


class FlightDataModule(_Base):
    def __init__(self, data_cfg, spec, batch_size: int | None = None, val_fraction: float | None = None,
                 seed: int | None = None, num_workers: int | None = None, generator=None,
                 shuffle_seed: int | None = None):
        super().__init__()
        over = {k: v for k, v in (("batch_size", batch_size), ("val_fraction", val_fraction),
                                  ("split_seed", seed), ("num_workers", num_workers)) if v is not None}
        self.cfg = dcfg.resolve({**to_plain(data_cfg), **over})  # all config errors raise here
        from aermani.models.base import WindowSpec

        self.vehicle = vehicle_from_config(self.cfg["vehicle"], "data.vehicle")
        if not isinstance(spec, WindowSpec):  # a dict or any object with history/horizon: WindowSpec checks it
            d = dict(spec) if isinstance(spec, dict) else {"history": spec.history, "horizon": spec.horizon}
            spec = WindowSpec(**{**dcfg.window_dims(self.cfg), **d})
        L, S = int(spec.history), int(spec.horizon)
        self.spec, self.L, self.S = spec, L, S
        self.batch_size = int(self.cfg["batch_size"])
        self.num_workers = int(self.cfg["num_workers"])
        seed_ = self.cfg["split_seed"]
        self.split_seed = int(self.cfg["seed"] if seed_ is None else seed_)
        # The training order belongs to the run (its seed), the split to the data: training seeds then differ in
        # the batches they see, not only in initialization.
        self.shuffle_seed = self.split_seed if shuffle_seed is None else int(shuffle_seed)
        self._generator = generator
        self._ready = False
        self.val_windows: int | None = None  # validation scores this many held-out windows (None: all)
        self.schema = DATA_SCHEMA
        self.normalizer: Normalizer | None = None
        self.dataset = None
        self.dataset_meta: dict | None = None
        self.data_key: str | None = None  # store.content_key of the loaded dataset

    # -- lightning hooks ---------------------------------------------------------------------
    def prepare_data(self) -> None:
        """Generate-and-cache on one process (rank 0); setup() then only loads."""
        from aermani.data.sources import load

        self._loaded = load(self.cfg, generator=self._generator)

    def setup(self, stage: str | None = None) -> None:
        if self._ready:
            return
        from aermani.data.sources import load

        ds = getattr(self, "_loaded", None) or load(self.cfg, generator=self._generator)
        self._loaded = None
        self.dataset, self.dataset_meta = ds, ds.meta
        self.vehicle = ds.vehicle
        dims = {**dcfg.window_dims(self.cfg), **self.vehicle.window_dims()}
        dims["frame_dim"] += dims["extra_dim"]
        if dims != {k: getattr(self.spec, k) for k in dims}:
            raise UserError(f"the data are vehicle {self.vehicle.name}'s with {dims['extra_dim']} oracle input(s) "
                            f"(frame_dim={dims['frame_dim']}, h_dim={dims['h_dim']}); the window spec has "
                            f"frame_dim={self.spec.frame_dim}, h_dim={self.spec.h_dim}, "
                            f"extra_dim={self.spec.extra_dim}")
        self.oracle = tuple(self.cfg["oracle_inputs"])
        lacking = [k for k in self.oracle if k not in ds.train or k not in ds.validation]
        if lacking:
            raise UserError(f"data.oracle_inputs names {lacking}, which this dataset does not hold per sample "
                            f"(source {self.cfg['source']!r}); allowed: {', '.join(dcfg.ORACLE_FIELDS)} where held")
        self.data_key = content_key(ds)
        tr = ds.train
        try:
            self.train_segments, self.val_segments, self.train_ends, self.val_ends = split_windows(
                tr["segment"], self.L, self.S, self.cfg["val_fraction"], self.split_seed,
                ds.meta.get("heldout_segments"))  # a source may hold out whole flights (nanobench)
        except ValueError as e:
            raise ValueError(f"{e} (segment_s={self.cfg['segment_s']}, log_hz={self.cfg['log_hz']})") from None
        n = len(tr["t"])
        fmask = covered_mask(n, self.train_ends, -self.L, 0)
        hmask = covered_mask(n, self.train_ends, 0, self.S - 1)
        blocks = [slice(lo, min(lo + BLOCK_ROWS, n)) for lo in range(0, n, BLOCK_ROWS)] or [slice(0, 0)]
        self.normalizer = Normalizer.fit_blocks((frame_rows(tr, b, self.oracle)[fmask[b]] for b in blocks),
                                                (tr["H"][b][hmask[b]] for b in blocks))
        # Normalized float32 per sample, filled block by block from the (memory-mapped) flight arrays.
        self.F_n = torch.empty(n, self.spec.frame_dim, dtype=torch.float32)
        self.H_n, self.T_n = (torch.empty(n, self.spec.h_dim, dtype=torch.float32) for _ in range(2))
        for b in blocks:
            self.F_n[b] = self.normalizer.normalize_frames(torch.as_tensor(frame_rows(tr, b, self.oracle),
                                                                           dtype=torch.float32))
            self.H_n[b] = self.normalizer.normalize_h(torch.as_tensor(np.array(tr["H"][b]), dtype=torch.float32))
            self.T_n[b] = self.normalizer.normalize_commands(torch.as_tensor(np.array(tr["tau"][b]),
                                                                             dtype=torch.float32))
        for k in ("chi", "chi_dot", "tau", "H", *self.oracle):
            release_pages(tr[k])
        self._ready = True

    # -- loaders -----------------------------------------------------------------------------
    def _loader(self, ends: np.ndarray, shuffle: bool) -> DataLoader:
        ds = WindowBatches(self.F_n, self.H_n, ends, self.L, self.S, self.T_n)
        if shuffle:
            g = torch.Generator().manual_seed(self.shuffle_seed)
            base = RandomSampler(range(len(ds)), generator=g)
        else:
            base = SequentialSampler(range(len(ds)))
        return DataLoader(ds, batch_size=None, sampler=BatchSampler(base, self.batch_size, drop_last=False),
                          num_workers=self.num_workers, persistent_workers=self.num_workers > 0)

    def train_dataloader(self) -> DataLoader:
        self.setup()
        return self._loader(self.train_ends, shuffle=True)

    def val_dataloader(self) -> DataLoader:
        self.setup()
        ends = self.val_ends if len(self.val_ends) else self.train_ends[: self.batch_size]
        return self._loader(evenly_spaced(ends, self.val_windows), shuffle=False)

    # -- extras ------------------------------------------------------------------------------
    @property
    def num_train_windows(self) -> int:
        self.setup()
        return len(self.train_ends)

    @property
    def validation_source(self) -> str:
        self.setup()
        return "validation_flight" if len(self.dataset.validation.get("t", ())) else "heldout_segments"

    def validation_flight_windows(self) -> tuple[np.ndarray, np.ndarray]:
        """(frames (n, L+1, frame_dim), H (n, S, h_dim)) float64 physical: every valid window of the validation
        flight."""
        self.setup()
        v = self.dataset.validation
        if self.validation_source == "validation_flight":
            return gather_windows(v, window_starts(v["segment"], self.L, self.S), self.L, self.S, extra=self.oracle)
        return gather_windows(self.dataset.train, self.val_ends, self.L, self.S, extra=self.oracle)

    def validation_flight_tau(self) -> np.ndarray:
        """The logged commands tau_t..tau_{t+S-1} (n, S, h_dim) of validation_flight_windows()' windows, physical."""
        self.setup()
        v = self.dataset.validation
        if self.validation_source == "validation_flight":
            return gather_tau(v, window_starts(v["segment"], self.L, self.S), self.S)
        return gather_tau(self.dataset.train, self.val_ends, self.S)

    def prepare_subset(self, n: int, with_tau: bool = False) -> tuple[torch.Tensor, ...]:
        """A seeded random subset of at most n training windows, normalized float32: (frames, H), and their
        normalized commands tau_t..tau_{t+S-1} third when ``with_tau``."""
        b = self._batches()[self._prepare_pick(n)]
        return (b["frames"], b["H"], b["tau"]) if with_tau else (b["frames"], b["H"])

    def prepare_blocks(self, n: int, block: int):
        """prepare_subset(n)'s windows in blocks of at most ``block`` (in their order): an iterator of (frames, H,
        tau), each gathered when reached, so a streaming fit holds one block at a time."""
        pick, b = self._prepare_pick(n), self._batches()
        if int(block) < 1:
            raise ValueError(f"prepare_blocks needs block >= 1, got {block}")
        for lo in range(0, len(pick), int(block)):
            w = b[pick[lo:lo + int(block)]]
            yield w["frames"], w["H"], w["tau"]

    def _batches(self) -> WindowBatches:
        return WindowBatches(self.F_n, self.H_n, self.train_ends, self.L, self.S, self.T_n)

    def _prepare_pick(self, n: int) -> np.ndarray:
        """Indices into train_ends of prepare_subset(n)'s windows: at most n drawn without replacement (seeded by
        split_seed + 1), ascending; every window when there are at most n."""
        self.setup()
        if int(n) <= 0:
            raise ValueError(f"prepare_subset needs n > 0, got {n}")
        rng = np.random.default_rng(self.split_seed + 1)
        k = min(int(n), len(self.train_ends))
        return np.sort(rng.choice(len(self.train_ends), size=k, replace=False))
