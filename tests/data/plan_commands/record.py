"""PY for capture.sh: records each train.py / evaluate.py / data-generation command line the bash script runs (one
shell-quoted line each, in $RECORD) and leaves behind what tests/fake_commands.py writes; every other call (Hydra's
`--cfg job`, `-c`, the experiments' readers) runs for real, except tables.py (its pages are not compared)."""

import os
import shlex
import sys

from fake_commands import fake

argv = sys.argv[1:]
if (argv[0] in ("train.py", "evaluate.py") and "--cfg" not in argv) or argv[:2] == ["-m", "aermani.data.generate"]:
    with open(os.environ["RECORD"], "a") as f:
        f.write(shlex.join(argv) + "\n")
    if argv[0] != "-m":
        fake(argv)
elif argv[0] != "experiments/tables.py":
    os.execv(os.environ["REAL_PY"], [os.environ["REAL_PY"], *argv])
