"""The paper's figures from trained runs (checkpoints as arguments; the data is the one the run trained on).

    python -m experiments.study.figures tsne      --run <run dir | its predictor>       Fig. 2: t-SNE of measured H
    python -m experiments.study.figures pca       --regime <ckpt> --plain <ckpt>         Fig. 4: PCA of predicted H
    python -m experiments.study.figures mission   --closed-loop <dir> <dir> [--labels A B]   Fig. 3: missions flown
    python -m experiments.study.figures embedding --regime <ckpt>                         r_t over grasps/releases
    python -m experiments.study.figures all --regime <ckpt> --plain <ckpt> [--closed-loop <dir> <dir>]

A checkpoint is a run folder or its predictor; the run folder's .hydra/config.yaml says which dataset it was trained
on (the cached one is loaded, or generated again from that config). --closed-loop takes evaluate.py eval=closed_loop run
folders (their plots/ hold the flown paths). Each figure is written to --out-dir (default experiments/results/figures)
with a .md beside it stating command, commit, hardware, wall time and the checkpoints' training budget.
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
import time
from pathlib import Path

import numpy as np

from aermani.atomic_files import write_text

from .. import RESULTS
from ..provenance import header, pyplot, save_figure, write_json
from ..runs import read_metrics

# store.py's label codes (OPTIONAL fields)
LABELS = {"arm_pose_class": ("arm configuration", ("tucked", "forward", "back")),
          "speed_class": ("speed", ("< 0.5 m/s", "0.5-1.0 m/s", "> 1.0 m/s")),
          "trajectory_family": ("trajectory family", ("random sinusoids", "lemniscate", "hover"))}


def _ckpt(path: Path) -> Path:
    """A run folder's artifact (conventions.run_artifact), or `path` itself when it is one."""
    from aermani.conventions import run_artifact

    path = Path(path)
    return path if (path / "config.json").is_file() or not path.is_dir() else run_artifact(path)


def load(path: Path):
    """(artifact, datamodule over the run's training data with the artifact's window)."""
    from omegaconf import OmegaConf

    from aermani.data.datamodule import FlightDataModule
    from aermani.runtime.artifact import load_artifact

    ckpt = _ckpt(path)
    cfg_file = ckpt.parent / ".hydra" / "config.yaml"
    if not cfg_file.is_file():
        raise SystemExit(f"{ckpt}: no {cfg_file} beside it; pass a train.py run folder or its predictor")
    art = load_artifact(ckpt)
    data = OmegaConf.to_container(OmegaConf.load(cfg_file).data, resolve=True)
    dm = FlightDataModule(data, art.spec)
    dm.setup()
    return art, dm


def predict(art, frames: np.ndarray, seed: int = 0, chunk: int = 2048) -> np.ndarray:
    """Physical frames (N, L+1, 24) -> the model's point estimate of H_t (N, 8), physical."""
    import torch

    g = torch.Generator().manual_seed(seed)
    out = []
    with torch.inference_mode():
        for i in range(0, len(frames), chunk):
            f = art.normalizer.normalize_frames(torch.as_tensor(frames[i:i + chunk], dtype=torch.float32))
            out.append(art.normalizer.denormalize_h(art.model.predict(f, g)[:, 0]).double().numpy())
    return np.concatenate(out)


def pca(x: np.ndarray, k: int = 2):
    """(mean, components (k, D)) of x (N, D) by SVD."""
    mu = x.mean(0)
    _, _, vt = np.linalg.svd(x - mu, full_matrices=False)
    return mu, vt[:k]


def _color_panel(fig, ax, xy, values, field: str):
    if field in LABELS:
        title, names = LABELS[field]
        for code in np.unique(values):
            m = values == code
            name = names[code] if 0 <= code < len(names) else "unknown"
            ax.scatter(xy[m, 0], xy[m, 1], s=2, label=name)
        ax.legend(fontsize=7, markerscale=4)
    else:
        title = "payload [g]"
        sc = ax.scatter(xy[:, 0], xy[:, 1], s=2, c=1000 * values, cmap="viridis")
        fig.colorbar(sc, ax=ax)
    ax.set_title(title, fontsize=9)
    ax.set_xticks([]), ax.set_yticks([])


def fig_tsne(run: Path, out: Path, n: int, seed: int) -> tuple[Path, dict]:
    from sklearn.manifold import TSNE

    _, dm = load(run)
    ds = dm.dataset
    fields = ["payload_mass", *LABELS]
    arrays = [a for a in (ds.train, ds.validation) if len(a.get("t", ()))]
    H = np.concatenate([a["H"] for a in arrays])
    lab = {f: np.concatenate([a[f] for a in arrays]) for f in fields if all(f in a for a in arrays)}
    pick = np.sort(np.random.default_rng(seed).choice(len(H), size=min(n, len(H)), replace=False))
    Hn = (H[pick] - H.mean(0)) / H.std(0).clip(1e-9)
    xy = TSNE(2, perplexity=min(30.0, (len(pick) - 1) / 3), init="pca", random_state=seed).fit_transform(Hn)
    plt = pyplot()
    fig, axs = plt.subplots(2, 2, figsize=(9, 8))
    for ax, f in zip(axs.ravel(), ["arm_pose_class", "payload_mass", "trajectory_family", "speed_class"]):
        if f in lab:
            _color_panel(fig, ax, xy, lab[f][pick], f)
        else:
            ax.set_title(f"{f}: not recorded in this dataset", fontsize=9)
    fig.suptitle(f"t-SNE of measured H ({len(pick)} of {len(H)} samples, standardized)", fontsize=10)
    return save_figure(fig, out / "fig2_tsne.png"), {"samples": int(len(pick))}


def fig_pca(regime: Path, plain: Path, out: Path, seed: int) -> tuple[Path, dict]:
    """Held-out training segments (every payload and event, unlike the 100 g validation flight): PCA of the truth,
    both models' predictions in the truth's axes, and their error distributions."""
    from aermani.data.windows import gather_windows

    arts = {}
    for name, path in (("with regime", regime), ("without regime", plain)):
        arts[name] = load(path)
    dms = [dm for _, dm in arts.values()]
    deep = max(dms, key=lambda d: d.L)  # the longest window's ends are valid for every shorter one
    tr, ends = deep.dataset.train, deep.val_ends
    preds, H = {}, None
    for name, (art, dm) in arts.items():
        frames, h = gather_windows(tr, ends, dm.L, dm.S)
        preds[name], H = predict(art, frames, seed), h[:, 0]
    std = deep.normalizer.h_std.double().numpy()
    mu, comp = pca(H / std)
    proj = lambda x: (x / std - mu) @ comp.T  # noqa: E731
    plt = pyplot()
    fig, axs = plt.subplots(2, 3, figsize=(13, 7.5))
    payload = 1000 * tr["payload_mass"][ends]
    lim = None
    for ax, (name, x) in zip(axs[0], (("truth H", H), *preds.items())):
        xy = proj(x)
        sc = ax.scatter(xy[:, 0], xy[:, 1], s=2, c=payload, cmap="viridis")
        lim = lim or (ax.get_xlim(), ax.get_ylim())
        ax.set_xlim(*lim[0]), ax.set_ylim(*lim[1])
        ax.set_title(name, fontsize=9)
    fig.colorbar(sc, ax=axs[0].tolist(), label="payload [g]")
    errs = {k: np.sqrt(np.mean(((p - H) / std) ** 2, axis=1)) for k, p in preds.items()}
    bins = np.linspace(0, np.percentile(np.concatenate(list(errs.values())), 99), 50)
    summary = {}
    for k, e in errs.items():
        axs[1, 0].hist(e, bins=bins, alpha=0.5, label=f"{k}: median {np.median(e):.3f}")
        summary[k] = {"rmse_norm": float(np.sqrt(np.mean(((preds[k] - H) / std) ** 2))),
                      "median_window_error": float(np.median(e))}
    axs[1, 0].set_xlabel("per-window RMSE over H1..H8 (normalized)"), axs[1, 0].legend(fontsize=7)
    width = 0.4
    for i, (k, p) in enumerate(preds.items()):
        axs[1, 1].bar(np.arange(8) + i * width, np.sqrt(np.mean(((p - H) / std) ** 2, axis=0)), width, label=k)
    axs[1, 1].set_xticks(np.arange(8) + width / 2, [f"H{i + 1}" for i in range(8)])
    axs[1, 1].set_ylabel("RMSE (normalized)"), axs[1, 1].legend(fontsize=7)
    for k, e in errs.items():
        axs[1, 2].plot(np.sort(e), np.linspace(0, 1, len(e)), label=k)
    axs[1, 2].set_xlabel("per-window RMSE"), axs[1, 2].set_ylabel("fraction of windows")
    fig.suptitle(f"PCA of H on {len(H)} held-out windows (axes fitted on the truth)", fontsize=10)
    return save_figure(fig, out / "fig4_pca.png"), summary


def fig_mission(dirs: list[Path], labels: list[str], out: Path) -> tuple[Path, dict]:
    """The closed-loop evaluation saves one flown path and one error plot per cell; side by side per method."""
    plt = pyplot()
    found = []
    for d in dirs:
        paths = sorted((Path(d) / "plots").glob("*_path.png"))
        if not paths:
            raise SystemExit(f"{d}: no plots/*_path.png (run evaluate.py eval=closed_loop with eval.plots=true)")
        found.append((paths[0], paths[0].with_name(paths[0].name.replace("_path", "_error"))))
    fig, axs = plt.subplots(2, len(dirs), figsize=(6 * len(dirs), 9), squeeze=False)
    summary = {}
    for j, (d, label, (path, err)) in enumerate(zip(dirs, labels, found)):
        m = read_metrics(d)
        cell = path.name.replace("_path.png", "")
        rmse, fails = m.get(f"closed_loop/{cell}/rmse_mean"), m.get(f"closed_loop/{cell}/failures")
        summary[label] = {"cell": cell, "rmse_mean": rmse, "failures": fails,
                          "trials": m.get(f"closed_loop/{cell}/trials")}
        for i, img in enumerate((path, err)):
            axs[i, j].imshow(plt.imread(img)) if img.is_file() else None
            axs[i, j].axis("off")
        score = (f", RMSE {rmse:.3f} m" if rmse is not None else "") + (f", {fails:g} failed" if fails else "")
        axs[0, j].set_title(f"{label}: {cell}{score} (first trial shown)", fontsize=10)
    return save_figure(fig, out / "fig3_mission.png"), summary


def _event_times(t: np.ndarray, payload: np.ndarray) -> list[tuple[float, str]]:
    idx = np.flatnonzero(np.diff(payload) != 0) + 1
    return [(float(t[i]), "grasp" if payload[i] > payload[i - 1] else "release") for i in idx]


def response(t: np.ndarray, r: np.ndarray, te: float) -> dict | None:
    """How r_t moves at an event at te: pre = mean over [te-2, te), post = mean over [te+2, te+4); the progress
    (r - pre).(post - pre)/|post - pre|^2 reaches 0.5 and 0.9 after t50 and t90 s; shift = |post - pre| in units of
    the pre-event spread (how far r_t moves compared with its own wander)."""
    pre, post = r[(t >= te - 2) & (t < te)], r[(t >= te + 2) & (t < te + 4)]
    if len(pre) < 10 or len(post) < 10:
        return None
    d = post.mean(0) - pre.mean(0)
    prog = (r - pre.mean(0)) @ d / max(float(d @ d), 1e-12)
    after = t >= te
    reach = lambda q: float(t[after][np.argmax(prog[after] >= q)] - te) if (prog[after] >= q).any() else None  # noqa
    spread = float(np.sqrt(np.mean(np.sum((pre - pre.mean(0)) ** 2, axis=1)))) or 1e-12
    return {"t": te, "t50_s": reach(0.5), "t90_s": reach(0.9), "shift_over_spread": float(np.linalg.norm(d) / spread)}


def fig_embedding(regime: Path, out: Path) -> tuple[Path, dict]:
    """r_t (the encoder's output on each window) along the training flight with the most payload events."""
    import torch

    from aermani.data.windows import gather_windows, window_starts

    art, dm = load(regime)
    enc = getattr(art.model, "encoder", None)
    if enc is None:
        raise SystemExit(f"{_ckpt(regime)} is model {art.model_name!r}, which has no encoder; pass regime_diffusion")
    tr = dm.dataset.train
    flights = np.unique(tr["flight"])
    counts = [len(_event_times(tr["t"][tr["flight"] == f], tr["payload_mass"][tr["flight"] == f])) for f in flights]
    flight = int(flights[int(np.argmax(counts))])
    ends = window_starts(tr["segment"], dm.L, dm.S)
    ends = ends[tr["flight"][ends] == flight]
    frames, _ = gather_windows(tr, ends, dm.L, dm.S)
    with torch.inference_mode():
        r = enc(art.normalizer.normalize_frames(torch.as_tensor(frames, dtype=torch.float32))).double().numpy()
    t, payload = tr["t"][ends], 1000 * tr["payload_mass"][ends]
    mu, comp = pca(r)
    z = (r - mu) @ comp.T
    events = _event_times(t, payload)
    resp = [x for x in (response(t, r, te) for te, _ in events) if x is not None]
    plt = pyplot()
    fig, axs = plt.subplots(3, 1, figsize=(10, 8), sharex=True, gridspec_kw={"height_ratios": [2, 2, 1]})
    for i, ax in enumerate(axs[:2]):
        sc = ax.scatter(t, z[:, i], s=2, c=payload, cmap="viridis")
        ax.set_ylabel(f"r_t PC{i + 1}")
    fig.colorbar(sc, ax=axs.tolist(), label="payload [g]")  # all three rows, so their time axes stay aligned
    axs[2].plot(t, payload, "k", lw=1)
    axs[2].set_ylabel("payload [g]"), axs[2].set_xlabel("t [s]")
    for te, kind in events:
        for ax in axs:
            ax.axvline(te, color="r" if kind == "grasp" else "b", ls=":", lw=1)
    t50 = [x["t50_s"] for x in resp if x["t50_s"] is not None]
    speed = f"median t50 {np.median(t50):.2f} s over {len(t50)} events" if t50 else "no event with 2 s either side"
    axs[0].set_title(f"regime embedding r_t ({r.shape[1]}-D, PCA) over training flight {flight}: {speed}", fontsize=9)
    return save_figure(fig, out / "embedding_rt.png"), {"flight": flight, "events": resp}


def _budget(*ckpts) -> str:
    from aermani.runtime.artifact import load_artifact

    steps = [load_artifact(_ckpt(c)).meta.get("trained_steps") for c in ckpts if c]
    return f"checkpoints trained {steps} steps (the paper's: 50000)" if steps else "no checkpoint"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("figure", choices=("tsne", "pca", "mission", "embedding", "all"))
    ap.add_argument("--run", type=Path, help="tsne: a run folder or checkpoint (default: --regime)")
    ap.add_argument("--regime", type=Path, help="a regime_diffusion run folder or its predictor")
    ap.add_argument("--plain", type=Path, help="a diffusion (no encoder) run folder or its predictor")
    ap.add_argument("--closed-loop", type=Path, nargs="+", default=[], help="evaluate.py eval=closed_loop folders")
    ap.add_argument("--labels", nargs="+", default=None, help="one per --closed-loop folder")
    ap.add_argument("--samples", type=int, default=3000, help="tsne: samples embedded")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out-dir", type=Path, default=RESULTS / "figures")
    a = ap.parse_args(argv)
    want = ("tsne", "pca", "mission", "embedding") if a.figure == "all" else (a.figure,)
    need = {"tsne": [a.run or a.regime], "pca": [a.regime, a.plain], "embedding": [a.regime]}
    for f in want:
        if f in need and not all(need[f]):
            ap.error(f"{f} needs " + {"tsne": "--run or --regime", "pca": "--regime and --plain",
                                      "embedding": "--regime"}[f])
    if "mission" in want and a.figure == "mission" and not a.closed_loop:
        ap.error("mission needs --closed-loop <dir> [<dir> ...]")
    labels = a.labels or [Path(d).parent.name if Path(d).name == "closed_loop" else Path(d).name for d in a.closed_loop]
    if len(labels) != len(a.closed_loop):
        ap.error(f"--labels has {len(labels)} names for {len(a.closed_loop)} --closed-loop folders")
    command = shlex.join(["python", "-m", "experiments.study.figures", *(sys.argv[1:] if argv is None else argv)])
    jobs = {"tsne": lambda: fig_tsne(a.run or a.regime, a.out_dir, a.samples, a.seed),
            "pca": lambda: fig_pca(a.regime, a.plain, a.out_dir, a.seed),
            "mission": lambda: fig_mission(a.closed_loop, labels, a.out_dir),
            "embedding": lambda: fig_embedding(a.regime, a.out_dir)}
    for f in want:
        if f == "mission" and not a.closed_loop:
            continue
        t0 = time.perf_counter()
        png, summary = jobs[f]()
        wall = time.perf_counter() - t0
        ckpts = {"tsne": [a.run or a.regime], "pca": [a.regime, a.plain], "embedding": [a.regime]}.get(f, [])
        write_json(png.with_suffix(".json"), summary)
        write_text(png.with_suffix(".md"), header(png.stem, command, "see 'written at'", wall, _budget(*ckpts),
                                                 [f"inputs: {[str(c) for c in ckpts or a.closed_loop]}"])
                   + f"\n![{png.stem}]({png.name})\n\n```json\n{json.dumps(summary, indent=1)}\n```\n")
        print(f"{png} ({wall:.1f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
