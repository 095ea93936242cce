"""The experiments behind the results pages (experiments/results/): benchmarks, studies, their readers and pages.

A package: run a script as ``python -m experiments.<name>`` (``experiments.study.<name>``, ``experiments.plans.<name>``)
with the repository root importable (its folder, or ``PYTHONPATH=<root>``). Paths given on a command line are read
from the working directory; defaults and the commands the plans run are anchored at ROOT, whatever it is.
"""

from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]  # the repository: train.py, evaluate.py, conf/
RESULTS = ROOT / "experiments" / "results"
