"""Collect Table I (open loop) and Table II (closed loop) from evaluation run folders' metrics.json.

    python -m experiments.tables --open outputs/zoo/open_loop --closed outputs/zoo/closed_loop \
        --out experiments/results/zoo_tables.md

Each of --open/--closed is a folder holding one sub-folder per method (its name is the row label, e.g. mlp,
linear_frame, linear_window), each with the metrics.json that evaluate.py wrote. Table I has, per model, the point
estimate per component and its mean (probabilistic models: the mean of eval.point_samples draws), the single-draw
mean, the events flight (all windows and those just after a grasp or release), the controller-shift flight, CRPS
and coverage; diffusion models get an H^0 and an H^1 row, H^1 being what the closed loop flies by default. Table II
takes its cells from the metrics' keys. Folders named `<method>_s<seed>` are one method's training seeds: their
numbers are averaged, with the std over seeds beside them (experiments/plans/benchmark.py writes such folders). Prints
the Markdown tables (with the paper's rows for reference) and writes them to --out.
"""

from __future__ import annotations

import argparse
import re
from pathlib import Path

import numpy as np

from aermani.atomic_files import write_text
from aermani.eval.metrics import markdown_table
from aermani.eval.open_loop import TABLE1_SUMMARY, metrics_h_dim, table1_headers, table1_rows

from .runs import method_of, read_metrics

ORDER = ["none", "asmc_integral", "linear_frame", "linear_window", "linear", "sysid", "mlp", "gp", "gpt2", "diffusion",
         "regime_diffusion", "oracle_mlp", "oracle_diffusion"]
LABEL = {"none": "ASMC (controller alone)", "asmc_integral": "ASMC + integral (controller alone)",
         "linear_frame": "Linear (frame)", "linear_window": "Linear (window)", "linear": "Linear", "sysid": "SysID",
         "mlp": "DNN", "gp": "GP", "gpt2": "GPT-2", "diffusion": "Diffusion",
         "regime_diffusion": "Proposed (regime diffusion)", "oracle_mlp": "Oracle: DNN + true regime",
         "oracle_diffusion": "Oracle: Diffusion + true regime"}
PAPER_T1 = {"sysid": [0.125, 0.133, 0.179, 0.175, 0.178, 0.182, 0.190, 0.198],
            "mlp": [0.081, 0.082, 0.087, 0.118, 0.131, 0.149, 0.107, 0.112],
            "gp": [0.076, 0.075, 0.077, 0.109, 0.124, 0.132, 0.101, 0.110],
            "gpt2": [0.074, 0.075, 0.077, 0.103, 0.121, 0.131, 0.099, 0.109],
            "diffusion": [0.064, 0.067, 0.068, 0.091, 0.101, 0.113, 0.083, 0.094],
            "regime_diffusion": [0.045, 0.046, 0.049, 0.077, 0.081, 0.089, 0.064, 0.071]}
PAPER_T2 = {"none": [0.138, 0.194, 0.216, 0.299], "mlp": [0.125, 0.155, 0.179, 0.237],
            "gp": [0.122, 0.146, 0.171, 0.224], "gpt2": [0.117, 0.141, 0.168, 0.219],
            "diffusion": [0.102, 0.122, 0.152, 0.176], "regime_diffusion": [0.083, 0.102, 0.111, 0.144]}



def _merge(runs: list[dict]) -> dict:
    """One method's runs over training seeds: each number's mean, its std over seeds under `<key>@std`, failure
    and trial counts summed, `@seeds` the number of runs."""
    keys = set.intersection(*(set(m) for m in runs))
    out = {"@seeds": len(runs)}
    for k in keys:
        values = np.array([m[k] for m in runs], float)
        summed = k.endswith("/failures") or k.endswith("/trials")
        out[k] = float(values.sum() if summed else values.mean())
        out[f"{k}@std"] = float(values.std(ddof=1)) if len(values) > 1 else 0.0
    return out


def by_method(folder: Path) -> dict:
    """Method name -> metrics merged over its seeds (folders `<method>_s<seed>`; other folders are one run)."""
    groups: dict[str, list[dict]] = {}
    for p in sorted(folder.glob("*/metrics.json")):
        groups.setdefault(method_of(p.parent.name), []).append(read_metrics(p))
    runs = {name: _merge(ms) for name, ms in groups.items()}
    return dict(sorted(runs.items(), key=lambda kv: ORDER.index(kv[0]) if kv[0] in ORDER else 99))


def mean_std_cell(m: dict, key: str) -> str:
    """'mean ± std over seeds' where there are several seeds, else the value."""
    if key not in m:
        return "n/a"
    return f"{m[key]:.3f} ± {m[key + '@std']:.3f}" if m["@seeds"] > 1 else f"{m[key]:.3f}"


def _f(v, fmt="{:.3f}") -> str:
    return "n/a" if v is None or v != v else fmt.format(v)  # v != v: NaN (no latency without a model)


def table1(folder: Path) -> str:
    rows, n, h_dim = [], set(), 8
    for name, m in by_method(folder).items():
        h_dim = metrics_h_dim(m) or h_dim
        label = "H_hat = 0" if name == "none" else LABEL.get(name, name)
        rows += _with_seed_spread(table1_rows(m, label + _seeds(m)), m)
        n.update(v for k, v in m.items() if k.endswith("/point_samples"))
        if name in PAPER_T1 and h_dim == len(PAPER_T1[name]):  # the paper's rows are the simulated arm's
            paper = PAPER_T1[name]
            rows.append([f"_paper: {LABEL[name]}_"] + [f"_{v:.3f}_" for v in paper] + [f"_{sum(paper) / 8:.3f}_"]
                        + [""] * (len(TABLE1_SUMMARY) - 1))
    note = (f"Point estimate of probabilistic models: mean of {', '.join(str(int(v)) for v in sorted(n)) or 'n/a'} "
            "samples; '1 sample': one draw. Diffusion: H^0 and H^1 rows; the closed loop flies H^1 by default.\n\n")
    return note + markdown_table(table1_headers(h_dim), rows)


# Table I's summary columns after the method and the D components: offset -> metric
SUMMARY_COLUMNS = {1: "open_loop{step}/rmse_norm", 2: "open_loop{step}/rmse_norm_1sample",
                   3: "open_loop_events{step}/rmse_norm", 4: "open_loop_events_post{step}/rmse_norm",
                   5: "open_loop_shift{step}/rmse_norm"}


def _seeds(m: dict) -> str:
    return f" ({m['@seeds']} seeds)" if m["@seeds"] > 1 else ""


def _with_seed_spread(rows: list[list[str]], m: dict) -> list[list[str]]:
    """The summary columns of table1_rows' rows (H^0 first, then H^1 where scored) as mean ± std over seeds."""
    steps = ["", "_step1"][:len(rows)]
    h_dim = metrics_h_dim(m)
    for row, step in zip(rows, steps):
        for offset, key in SUMMARY_COLUMNS.items():
            row[h_dim + offset] = mean_std_cell(m, key.format(step=step))
    return rows


def closed_loop_cells(runs: dict) -> list[str]:
    """closed_loop/<cell>/rmse_mean cells of all runs, ordered by payload then speed."""
    cells = {k.split("/")[1] for m in runs.values() for k in m if re.fullmatch(r"closed_loop/p[^/]+/rmse_mean", k)}
    num = lambda c: tuple(float(x) for x in re.findall(r"[\d.]+", c)[:2])  # noqa: E731
    return sorted(cells, key=num)


def _count(m: dict, key: str) -> str:
    return str(int(m[key])) if key in m else "n/a"


def table2(folder: Path) -> str:
    runs = by_method(folder)
    cells = closed_loop_cells(runs)
    rows = []
    for name, m in runs.items():
        row = [LABEL.get(name, name) + _seeds(m)]
        for c in cells:
            # several seeds: the mean over seeds ± the std over seeds, then [the mean trial std within a seed]
            key = f"closed_loop/{c}/rmse_mean"
            trial_std = _f(m.get(f"closed_loop/{c}/rmse_std"))
            cell = f"{mean_std_cell(m, key)} [{trial_std}]" if m["@seeds"] > 1 else f"{_f(m.get(key))} ± {trial_std}"
            fails = m.get(f"closed_loop/{c}/failures", 0)
            row.append(cell + (f" ({int(fails)} failed)" if fails else ""))
        lat = [_f(m.get(f"closed_loop/latency_ms_{q}"), "{:.2f}") for q in ("p50", "p99")]
        row += [f"{_count(m, 'closed_loop/failures')}/{_count(m, 'closed_loop/trials')}", "/".join(lat)]
        rows.append(row)
        if name in PAPER_T2 and len(cells) == len(PAPER_T2[name]):
            rows.append([f"_paper: {LABEL[name]}_"] + [f"_{v:.3f}_" for v in PAPER_T2[name]] + ["", ""])
    return markdown_table(["method", *cells, "failures", "latency p50/p99 [ms]"], rows)


def trained_steps(train_folder: Path | None) -> dict[str, str]:
    """Method name -> its training budget from the training runs' metrics.json: the steps (a range where its seeds
    differ), 'fit' for a closed-form model (0 optimizer steps)."""
    steps: dict[str, set[int]] = {}
    for p in sorted(train_folder.glob("*/metrics.json")) if train_folder else ():
        steps.setdefault(method_of(p.parent.name), set()).add(int(read_metrics(p)["train/steps"]))
    return {name: "fit" if s == {0} else "-".join(str(v) for v in sorted({min(s), max(s)})) for name, s in
            steps.items()}


def summary(open_folder: Path, closed_folder: Path, train_folder: Path | None = None) -> str:
    """The headline table: per method Table I's mean at the step the closed loop flies (H^1 for diffusion), the
    windows after events, the controller-shift flight, and Table II's cells, each mean ± std over training seeds;
    with train_folder, each method's training steps."""
    opened, closed = by_method(open_folder), by_method(closed_folder)
    budgets = trained_steps(train_folder)
    cells = closed_loop_cells(closed)
    rows = []
    for name in dict.fromkeys([*closed, *opened]):
        o, c = opened.get(name, {}), closed.get(name, {"@seeds": 0})
        step = "_step1" if "open_loop_step1/rmse_norm" in o else ""
        row = [LABEL.get(name, name), str(max(o.get("@seeds", 0), c["@seeds"]))]
        row += [budgets.get(name, "n/a")] if train_folder else []
        row += [mean_std_cell(o, f"{p}{step}/rmse_norm") if o else "n/a"
                for p in ("open_loop", "open_loop_events_post", "open_loop_shift")]
        row += [mean_std_cell(c, f"closed_loop/{cell}/rmse_mean") if c["@seeds"] else "n/a" for cell in cells]
        rows.append(row)
    return markdown_table(["method", "seeds", *(["steps"] if train_folder else []), "Table I mean", "after events",
                           "ctrl shift", *cells], rows)


def page(open_folder: Path | None, closed_folder: Path | None) -> str:
    """Table I from the open-loop folders and Table II from the closed-loop ones, each under its heading."""
    parts = []
    if open_folder:
        parts.append("### Table I: open-loop RMSE of normalized H on the validation flight\n\n" + table1(open_folder))
    if closed_folder:
        parts.append("### Table II: closed-loop position RMSE [m]\n\nOne seed: mean ± std over trials. "
                     "Several training seeds: mean over seeds ± std over seeds "
                     "[mean trial std within a seed].\n\n" + table2(closed_folder))
    return "\n".join(parts)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--open", type=Path)
    ap.add_argument("--closed", type=Path)
    ap.add_argument("--out", type=Path)
    ap.add_argument("--train", type=Path, help="the training runs' folder: a steps column in the summary")
    ap.add_argument("--summary", action="store_true", help="print only the headline table (needs --open, --closed)")
    a = ap.parse_args(argv)
    if a.summary:
        print(summary(a.open, a.closed, a.train), end="")
        return
    text = page(a.open, a.closed)
    print(text)
    if a.out:
        write_text(a.out, text)


if __name__ == "__main__":
    main()
