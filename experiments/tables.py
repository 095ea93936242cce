"""Collect Table I (open loop) and Table II (closed loop) from evaluation run folders' metrics.json.

    python experiments/tables.py --open outputs/zoo/open_loop --closed outputs/zoo/closed_loop \
        --out experiments/results/zoo_tables.md

Each of --open/--closed is a folder holding one sub-folder per method (its name is the row label), each with the
metrics.json that evaluate.py wrote. Prints the Markdown tables (with the paper's rows for reference) and
writes them to --out.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

H = [f"H{i}" for i in range(1, 9)]
CELLS = ["p300_v0.5", "p300_v1.0", "p500_v0.5", "p500_v1.0"]
ORDER = ["none", "sysid", "mlp", "gp", "gpt2", "diffusion", "regime_diffusion"]
LABEL = {"none": "ASMC (controller alone)", "sysid": "SysID", "mlp": "DNN", "gp": "GP", "gpt2": "GPT-2",
         "diffusion": "Diffusion", "regime_diffusion": "Proposed (regime diffusion)"}
PAPER_T1 = {"sysid": [0.125, 0.133, 0.179, 0.175, 0.178, 0.182, 0.190, 0.198],
            "mlp": [0.081, 0.082, 0.087, 0.118, 0.131, 0.149, 0.107, 0.112],
            "gp": [0.076, 0.075, 0.077, 0.109, 0.124, 0.132, 0.101, 0.110],
            "gpt2": [0.074, 0.075, 0.077, 0.103, 0.121, 0.131, 0.099, 0.109],
            "diffusion": [0.064, 0.067, 0.068, 0.091, 0.101, 0.113, 0.083, 0.094],
            "regime_diffusion": [0.045, 0.046, 0.049, 0.077, 0.081, 0.089, 0.064, 0.071]}
PAPER_T2 = {"none": [0.138, 0.194, 0.216, 0.299], "mlp": [0.125, 0.155, 0.179, 0.237],
            "gp": [0.122, 0.146, 0.171, 0.224], "gpt2": [0.117, 0.141, 0.168, 0.219],
            "diffusion": [0.102, 0.122, 0.152, 0.176], "regime_diffusion": [0.083, 0.102, 0.111, 0.144]}


def _runs(folder: Path) -> dict:
    runs = {p.parent.name: json.loads(p.read_text()) for p in sorted(folder.glob("*/metrics.json"))}
    return dict(sorted(runs.items(), key=lambda kv: ORDER.index(kv[0]) if kv[0] in ORDER else 99))


def _f(v, fmt="{:.3f}") -> str:
    return "n/a" if v is None else fmt.format(v)


def table1(folder: Path) -> str:
    lines = ["| method | " + " | ".join(H) + " | mean | CRPS | cov90 |", "|---" * 12 + "|"]
    for name, m in _runs(folder).items():
        vals = [_f(m.get(f"open_loop/rmse_norm/{h}")) for h in H]
        lines.append(f"| {LABEL.get(name, name)} | " + " | ".join(vals) +
                     f" | **{_f(m.get('open_loop/rmse_norm'))}** | {_f(m.get('open_loop/crps'))} | "
                     f"{_f(m.get('open_loop/coverage90'), '{:.2f}')} |")
        if name in PAPER_T1:
            lines.append(f"| _paper: {LABEL[name]}_ | " + " | ".join(f"_{v:.3f}_" for v in PAPER_T1[name]) +
                         " | | | |")
    return "\n".join(lines)


def table2(folder: Path) -> str:
    lines = ["| method | " + " | ".join(CELLS) + " | failures | latency p50/p99 [ms] |", "|---" * 7 + "|"]
    for name, m in _runs(folder).items():
        cells = []
        for c in CELLS:
            mean, std = m.get(f"closed_loop/{c}/rmse_mean"), m.get(f"closed_loop/{c}/rmse_std")
            fails = m.get(f"closed_loop/{c}/failures", 0)
            cells.append(f"{_f(mean)} ± {_f(std)}" + (f" ({fails} failed)" if fails else ""))
        lat = f"{_f(m.get('closed_loop/latency_ms_p50'), '{:.2f}')}/{_f(m.get('closed_loop/latency_ms_p99'), '{:.2f}')}"
        lines.append(f"| {LABEL.get(name, name)} | " + " | ".join(cells) +
                     f" | {m.get('closed_loop/failures', 'n/a')}/{m.get('closed_loop/trials', 'n/a')} | {lat} |")
        if name in PAPER_T2:
            lines.append(f"| _paper: {LABEL[name]}_ | " + " | ".join(f"_{v:.3f}_" for v in PAPER_T2[name]) + " | | |")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--open", type=Path)
    ap.add_argument("--closed", type=Path)
    ap.add_argument("--out", type=Path)
    a = ap.parse_args()
    parts = []
    if a.open:
        parts.append("### Table I: open-loop RMSE of normalized H on the validation flight\n\n" + table1(a.open))
    if a.closed:
        parts.append("### Table II: closed-loop position RMSE [m], mean ± std over trials\n\n" + table2(a.closed))
    text = "\n\n".join(parts) + "\n"
    print(text)
    if a.out:
        a.out.parent.mkdir(parents=True, exist_ok=True)
        a.out.write_text(text)


if __name__ == "__main__":
    main()
