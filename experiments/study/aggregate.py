"""One study's results page: mean +- std over seeds per setting, a figure with error bars per metric, and for the K
study the latency per K (DDPM and DDIM at fewer steps) with accuracy against cost.

    python -m experiments.study.aggregate outputs/study/<history|steps|embed> [--out-dir experiments/results]
        [--latency-path eager] [--wandb]

Writes <out-dir>/study_<study>.md and study_<study>.png (steps also study_steps_cost.png). Which metrics: see
readout.py. --wandb also logs the table and figures as media in an offline W&B run of the study's group.
"""

from __future__ import annotations

import argparse
import json
import math
import shlex
import sys
from pathlib import Path

from aermani.atomic_files import write_text
from aermani.eval.metrics import markdown_table

from .. import RESULTS
from ..provenance import header, pyplot, save_figure
from ..tables import PAPER_T1, PAPER_T2
from .grid import ASMC, DDIM5, PAPER, STUDIES, ZERO, parse_folder
from .readout import PLOTTED, TABLE_ONLY, collect, load_run, matching, mean_std, order, stats
# The paper's numbers for the rows it has: Table I mean over H1..H8 and Table II's 500 g, 1.0 m/s column.
PAPER_ROWS = {
    "paper: Proposed": {"open_loop/rmse_norm": sum(PAPER_T1["regime_diffusion"]) / 8,
                        "closed_loop/p500_v1.0/rmse_mean": PAPER_T2["regime_diffusion"][3]},
    "paper: Diffusion": {"open_loop/rmse_norm": sum(PAPER_T1["diffusion"]) / 8,
                         "closed_loop/p500_v1.0/rmse_mean": PAPER_T2["diffusion"][3]},
    "paper: ASMC": {"closed_loop/p500_v1.0/rmse_mean": PAPER_T2["none"][3]},
}


def _cell(s) -> str:
    m, sd, n = s
    return "n/a" if n == 0 else f"{m:.3f} ± {sd:.3f} ({n})"


def table(st: dict, settings: list[str], keys: list[str]) -> str:
    rows = [[s, *(_cell(st[s][k]) for k in keys)] for s in settings]
    rows += [[name, *(f"{row[k]:.3f}" if k in row else "" for k in keys)] for name, row in PAPER_ROWS.items()
             if any(k in row for k in keys)]
    return markdown_table(["setting", *(f"`{k}`" for k in keys)], rows)


def verdict(st: dict, study: str, key: str) -> str:
    """One sentence: the best value, whether its lead exceeds the seed spread, whether the paper's value is on the
    flat part (within the larger of the two stds of the best), and whether conditioning beats the zero point."""
    s = STUDIES[study]
    pts = [(v, st[f"{s.symbol}{v}"][key]) for v in s.values if f"{s.symbol}{v}" in st]
    pts = [(v, m) for v, m in pts if m[2] > 0]
    if not pts:
        return f"`{key}`: no run has it yet."
    best_v, best = min(pts, key=lambda p: p[1][0])
    worst_v, worst = max(pts, key=lambda p: p[1][0])
    spread = max(m[1] for _, m in pts)
    out = [f"`{key}`: best {s.symbol} = {best_v} ({best[0]:.3f}); best to worst ({worst_v}) differ by "
           f"{worst[0] - best[0]:.3f}, {'more' if worst[0] - best[0] > spread else 'less'} than the largest seed "
           f"std ({spread:.3f})"]
    paper = dict(pts).get(PAPER[s.symbol])
    if paper is not None:
        flat = paper[0] - best[0] <= max(paper[1], best[1])
        out.append(f"the paper's {s.symbol} = {PAPER[s.symbol]} is {'on' if flat else 'off'} the flat part "
                   f"({paper[0]:.3f})")
    zero = st.get(ZERO, {}).get(key)
    if zero is not None and zero[2] > 0:
        wins = [str(v) for v, m in pts if m[0] + m[1] < zero[0] - zero[1]]
        out.append(f"regime conditioning beats the no-encoder zero point ({zero[0]:.3f} ± {zero[1]:.3f}) beyond the "
                   f"seed spread at {s.symbol} = {', '.join(wins)}" if wins else
                   f"regime conditioning does not beat the no-encoder zero point ({zero[0]:.3f} ± {zero[1]:.3f}) "
                   "beyond the seed spread at any value (evidence: the table above)")
    return "; ".join(out) + "."


def figure(st: dict, study: str, keys: list[str], path: Path) -> Path:
    """One panel per metric: the study's curve with error bars, the zero point (and the controller alone) as bands,
    the paper's value dotted."""
    plt = pyplot()
    s = STUDIES[study]
    ncol = min(3, max(1, len(keys)))
    nrow = max(1, math.ceil(len(keys) / ncol))
    fig, axs = plt.subplots(nrow, ncol, figsize=(4.2 * ncol, 3.3 * nrow), squeeze=False)
    for ax in axs.ravel()[len(keys):]:
        ax.axis("off")
    for ax, key in zip(axs.ravel(), keys):
        pts = [(v, st[f"{s.symbol}{v}"][key]) for v in s.values if f"{s.symbol}{v}" in st]
        pts = [(v, m) for v, m in pts if m[2] > 0]
        if pts:
            ax.errorbar([v for v, _ in pts], [m[0] for _, m in pts], yerr=[m[1] for _, m in pts], fmt="o-",
                        capsize=3, color="tab:blue", label="regime diffusion")
        for name, color in ((ZERO, "tab:red"), (ASMC, "0.4")):
            ref = st.get(name, {}).get(key)
            if ref is not None and ref[2] > 0:
                ax.axhline(ref[0], color=color, lw=1, label=name.replace("_", " "))
                ax.axhspan(ref[0] - ref[1], ref[0] + ref[1], color=color, alpha=0.15, lw=0)
        ax.axvline(PAPER[s.symbol], color="k", ls=":", lw=1, label=f"paper {s.symbol}")
        ax.set_xscale("log")
        ax.set_xticks(list(s.values), [str(v) for v in s.values])
        ax.minorticks_off()
        ax.set_xlabel(s.label)
        ax.set_title(key, fontsize=8)
    axs[0][0].legend(fontsize=7)
    fig.suptitle(f"{study} study: mean ± std over seeds", fontsize=9)
    fig.tight_layout()
    return save_figure(fig, path)


def latencies(study_dir: Path, path_name: str) -> dict[str, dict[str, tuple]]:
    """{setting: {"ddpm" | "ddim": (mean, std, n)}} of bench_inference's batch-1 p50 [ms] for one path."""
    per: dict[str, dict[str, list]] = {}
    for f in sorted(study_dir.glob("*/bench/latency.jsonl")):
        setting = parse_folder(f.parent.parent.name)
        if setting is None:
            continue
        for line in f.read_text().splitlines():
            r = json.loads(line)
            if r.get("batch") == 1 and r.get("path") == path_name:
                per.setdefault(setting[0], {}).setdefault(f"{r['sched']}", []).append(r["p50_ms"])
    return {s: {k: mean_std(v) for k, v in d.items()} for s, d in per.items()}


ACCURACY = {"ddpm": "open_loop/rmse_norm", "ddim": f"{DDIM5.prefix}open_loop/rmse_norm"}  # each sampler's Table I mean


def cost_section(st: dict, lat: dict, settings: list[str], path_name: str, png: Path) -> str:
    none = (math.nan, math.nan, 0)
    rows = [[s, *(_cell(v) for sched, key in ACCURACY.items() for v in (lat[s].get(sched, none),
                                                                       st.get(s, {}).get(key, none)))]
            for s in settings if s in lat]
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(5.5, 3.8))
    for sched, marker, color in (("ddpm", "o", "tab:blue"), ("ddim", "s", "tab:green")):
        for s in settings:
            acc, d = st.get(s, {}).get(ACCURACY[sched]), lat.get(s, {}).get(sched)
            if acc and d and acc[2] and d[2]:
                ax.errorbar(d[0], acc[0], xerr=d[1], yerr=acc[1], fmt=marker, capsize=3,
                            color="tab:red" if s == ZERO else color)
                ax.annotate(s if sched == "ddpm" else f"{s} DDIM-5", (d[0], acc[0]), textcoords="offset points",
                            xytext=(4, 4), fontsize=7)
    ax.set_xscale("log")
    ax.set_xlabel(f"latency per call, batch 1, {path_name} [ms]")
    ax.set_ylabel("open_loop/rmse_norm")
    ax.set_title("accuracy against cost: DDPM with K steps (o), DDIM with 5 (s)", fontsize=9)
    fig.tight_layout()
    save_figure(fig, png)
    return ("## Latency per K\n\n`python -m experiments.bench_inference --checkpoint <run>/predictor` (one "
            f"thread, batch 1, path `{path_name}`), mean ± std over seeds. DDIM-5 is the same checkpoint drawn by "
            f"DDIM with 5 steps, scored by `evaluate.py eval=open_loop {' '.join(DDIM5.overrides)}` "
            f"(`<run>/{DDIM5.folder}`).\n\n"
            + markdown_table(["setting", "DDPM p50 [ms]", "`open_loop/rmse_norm`", "DDIM-5 p50 [ms]",
                              "DDIM-5 `open_loop/rmse_norm`"], rows) + f"\n![accuracy against cost]({png.name})\n")


def wall_and_budget(study_dir: Path, runs: dict) -> tuple[float, str, dict]:
    """Training plus closed-loop wall time of the study's runs, the steps they trained, and the runner's study.json."""
    meta_path = study_dir / "study.json"
    meta = json.loads(meta_path.read_text()) if meta_path.is_file() else {}
    seen, wall = set(), 0.0
    for folder in study_dir.iterdir():  # a run shared with another study counts once
        real = folder.resolve()
        if parse_folder(folder.name) and real not in seen:
            seen.add(real)
            m = load_run(folder)
            wall += sum(m.get(k, 0.0) for k in ("train/wall_s", "closed_loop/wall_s"))
    steps = sorted({int(m["train/steps"]) for seeds in runs.values() for m in seeds.values() if "train/steps" in m})
    budget = (f"{steps[0]}-{steps[-1]}" if len(steps) > 1 else str(steps[0]) if steps else "n/a") + \
        " training steps per run (reduced; the paper's: 50000)" + \
        (f", {meta['trials']} closed-loop trials" if "trials" in meta else "")
    return wall, budget, meta


def log_wandb(study: str, study_dir: Path, md: Path, pngs: list[Path], st: dict, keys: list[str], settings) -> None:
    import wandb

    run = wandb.init(project="aermani", group=study, job_type="aggregate", name=f"{study}_results",
                     dir=str(study_dir), mode="offline", config={"study": study})
    rows = [[s] + [st[s][k][0] for k in keys] + [st[s][k][1] for k in keys] for s in settings]
    run.log({"results": wandb.Table(columns=["setting", *keys, *[f"{k} std" for k in keys]], data=rows),
             **{p.stem: wandb.Image(str(p)) for p in pngs}, "page": wandb.Html(md.read_text())})
    run.finish()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("study_dir", type=Path)
    ap.add_argument("--out-dir", type=Path, default=RESULTS)
    ap.add_argument("--latency-path", default="eager", help="bench_inference path whose latency is reported")
    ap.add_argument("--wandb", action="store_true", help="log the page, table and figures to W&B (offline)")
    args = ap.parse_args(argv)
    study = args.study_dir.name
    if study not in STUDIES:
        raise SystemExit(f"{args.study_dir}: the folder name must be a study, one of {sorted(STUDIES)}")
    if not args.study_dir.is_dir():
        raise SystemExit(f"{args.study_dir} is not a folder (run python -m experiments.plans.study --study {study} "
                         "first)")
    runs = collect(args.study_dir)
    if not runs:
        raise SystemExit(f"{args.study_dir}: no <setting>_s<seed> folder with a metrics.json")
    all_keys = {k for seeds in runs.values() for m in seeds.values() for k in m}
    plotted = matching(all_keys, PLOTTED)
    keys = plotted + [k for k in matching(all_keys, TABLE_ONLY) if k not in plotted]
    settings = order(runs, study)
    st = stats(runs, keys)
    wall, budget, meta = wall_and_budget(args.study_dir, runs)
    me = shlex.join(["python", "-m", "experiments.study.aggregate", *(sys.argv[1:] if argv is None else argv)])
    command = (meta.get("command", "n/a") + "` then `" + me)
    png = args.out_dir / f"study_{study}.png"
    figure(st, study, plotted, png)
    parts = [header(f"Ablation: {STUDIES[study].label}", command, meta.get("commit", "n/a"), wall, budget,
                    [f"seeds: {sorted({s for seeds in runs.values() for s in seeds})}; cells are mean ± sample std "
                     "(ddof 1) over seeds (number of seeds)",
                     "the paper has no ablation numbers; its rows below are Table I's mean and Table II's "
                     "500 g, 1.0 m/s cell, for scale"]),
             "## Plotted scores\n", table(st, settings, plotted), f"\n![{study}]({png.name})\n",
             "## Other scores\n", table(st, settings, [k for k in keys if k not in plotted]), "## Verdicts\n",
             *[f"- {verdict(st, study, k)}" for k in plotted], ""]
    pngs = [png]
    if study == "steps":
        lat = latencies(args.study_dir, args.latency_path)
        cost = args.out_dir / "study_steps_cost.png"
        parts.append(cost_section(st, lat, settings, args.latency_path, cost))
        pngs.append(cost)
    md = write_text(args.out_dir / f"study_{study}.md", "\n".join(parts))
    print(md.read_text())
    if args.wandb:
        log_wandb(study, args.study_dir, md, pngs, st, keys, settings)
    return 0


if __name__ == "__main__":
    sys.exit(main())
