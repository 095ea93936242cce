"""Print the NanoBench split tables (data/nanobench_splits.py's VBAT_MEAN and SPLITS) from a copy of the release.

    python -m experiments.nanobench_splits <release folder>

The rules are nanobench_splits.derive's; the voltages are read from the logs (data/nanobench.py's airborne rows).
This is how the committed tables were written, before any model was trained; rerun it to check them.
"""

from __future__ import annotations

import sys

from aermani.data import nanobench_splits
from aermani.data.nanobench import survey


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 1:
        print("usage: python -m experiments.nanobench_splits <release folder>", file=sys.stderr)
        return 2
    infos = survey(argv[0])
    print(nanobench_splits.render(nanobench_splits.derive(infos), infos))
    return 0


if __name__ == "__main__":
    sys.exit(main())
