"""Draw one flight of a dataset to a PNG: 3-D path, joint angles, payload timeline, the 6+n H components.

    python -m aermani.data.plot outputs/datasets/<key> --split train --flight 2 --out flight2.png
    python -m aermani.data.plot --generate data.flight_s=60  # train.py's dataset under these Hydra overrides
    python -m aermani.data.plot logs/flight0.csv --vehicle arm  # a real-vehicle CSV log (logs.py schema)
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from aermani.atomic_files import save_figure
from aermani.vehicle import Vehicle, h_names, load_vehicle


def plot_flight(arrays: dict, out, vehicle: Vehicle, title: str = "") -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = arrays["t"]
    chi = arrays["chi"]
    H = arrays["H"]
    h_rows = -(-H.shape[1] // 4)
    fig = plt.figure(figsize=(15, 5 + 2.5 * h_rows), constrained_layout=True)
    gs = fig.add_gridspec(2 + h_rows, 4)
    ax = fig.add_subplot(gs[0:2, 0:2], projection="3d")
    ax.plot(chi[:, 0], chi[:, 1], chi[:, 2], lw=0.6, label="measured")
    if "chi_d" in arrays:
        ax.plot(arrays["chi_d"][:, 0], arrays["chi_d"][:, 1], arrays["chi_d"][:, 2], lw=0.5, ls="--", label="reference")
    ax.set_xlabel("x [m]"), ax.set_ylabel("y [m]"), ax.set_zlabel("z [m]"), ax.legend(loc="upper left")
    ax.set_title("path")
    aj = fig.add_subplot(gs[0, 2:])
    for i, name in enumerate(vehicle.joint_names, start=6):
        aj.plot(t, np.degrees(chi[:, i]), lw=0.7, label=name)
        if "chi_d" in arrays:
            aj.plot(t, np.degrees(arrays["chi_d"][:, i]), lw=0.5, ls="--", color=aj.lines[-1].get_color())
    aj.set_xlabel("t [s]"), aj.set_ylabel("joint [deg]")
    aj.set_title("joint angles (dashed: reference)" if vehicle.joint_names
                 else f"joint angles: vehicle {vehicle.name!r} has none")
    if vehicle.joint_names:
        aj.legend(loc="upper right")
    ap = fig.add_subplot(gs[1, 2:], sharex=aj)
    ap.fill_between(t, 1000 * arrays["payload_mass"], step="post", alpha=0.5, label="attached payload")
    if "condition_mass" in arrays:
        ap.plot(t, 1000 * arrays["condition_mass"], lw=0.8, ls=":", color="k", label="condition")
    ap.set_xlabel("t [s]"), ap.set_ylabel("payload [g]"), ap.legend(loc="upper right"), ap.set_title("payload timeline")
    for k in range(H.shape[1]):
        a = fig.add_subplot(gs[2 + k // 4, k % 4], sharex=aj)
        a.plot(t, H[:, k], lw=0.5, label="H (labels)")
        if "H_true" in arrays:
            a.plot(t, arrays["H_true"][:, k], lw=0.4, alpha=0.7, label="H (true accel)")
        a.set_title(h_names(H.shape[-1])[k], fontsize=9)
        a.set_ylabel("force [N]" if k < 3 else "torque [N m]", fontsize=8)  # H has tau's units per coordinate
        a.set_xlabel("t [s]")
        if k == 0:
            a.legend(fontsize=7, loc="upper right")
    fig.suptitle(title)
    out = save_figure(fig, out, dpi=110)
    plt.close(fig)
    return out


def select_flight(arrays: dict, flight: int) -> dict:
    ids = np.unique(arrays["flight"])
    if flight not in ids:
        raise ValueError(f"flight {flight} not in this split; flights: {ids.tolist()}")
    m = arrays["flight"] == flight
    return {k: v[m] for k, v in arrays.items()}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="aermani-plot-flight", description="Plot one flight to a PNG.")
    ap.add_argument("source", nargs="?", help="dataset directory or a CSV log")
    ap.add_argument("--generate", nargs="*", metavar="OVERRIDE",
                    help="use (generate if needed) train.py's dataset under these Hydra overrides (data.flight_s=60)")
    ap.add_argument("--split", default="train", choices=["train", "validation"])
    ap.add_argument("--flight", type=int, default=0)
    ap.add_argument("--out", default=None, help="PNG path (default: <source>/<split>_flight<k>.png)")
    ap.add_argument("--vehicle", default="arm", help="a CSV log's vehicle (conf/vehicle); a dataset records its own")
    args = ap.parse_args(argv)
    try:
        if args.generate is not None:
            from aermani.data.sources import load
            from aermani.data.generate import build_cfg

            ds = load(build_cfg(args.generate))
            arrays, where, vehicle = getattr(ds, args.split), ds.path, ds.vehicle
        elif args.source and Path(args.source).suffix == ".csv":
            from aermani.data.logs import load_csv_dataset

            vehicle = load_vehicle(args.vehicle)
            ds = load_csv_dataset({"source": "csv", "path": args.source, "vehicle": vehicle.as_dict()})
            arrays, where = ds.train, Path(args.source).parent
        elif args.source:
            from aermani.data.store import load_dataset

            ds = load_dataset(args.source)
            arrays, where, vehicle = getattr(ds, args.split), Path(args.source), ds.vehicle
        else:
            ap.error("give a dataset directory / CSV file, or --generate")
        one = select_flight(arrays, args.flight)
        out = args.out or Path(where) / f"{args.split}_flight{args.flight}.png"
        mass = 1000 * float(one.get("condition_mass", one["payload_mass"]).max())
        title = f"{args.split} flight {args.flight} ({mass:.0f} g condition, {one['t'][-1]:.0f} s)"
        p = plot_flight(one, out, vehicle, title)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(p)
    return 0


if __name__ == "__main__":
    sys.exit(main())
