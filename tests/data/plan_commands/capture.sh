#!/usr/bin/env bash
# How the .txt files here were made, from the runners the experiment plans replaced, at COMMIT (their last version) in
# a temporary worktree: experiments/benchmark.sh and experiments/real_nanobench.sh run with PY=record.py, and
# experiments/study/run.py's --dry-run, each at the parameters in the first line of its file; {out}, {data} and
# {commit} stand for OUT (or --root), DATA and the commit the study's commands record, {root} for the repository.
#   bash tests/data/plan_commands/capture.sh [COMMIT]        (default dbc3341)
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
root=$(cd "$here/../../.." && pwd)
COMMIT=${1:-dbc3341}
work=$(mktemp -d)
git -C "$root" worktree add --detach --quiet "$work/tree" "$COMMIT"
trap 'git -C "$root" worktree remove --force "$work/tree"; rm -rf "$work"' EXIT
printf '#!/usr/bin/env bash\nexec "$REAL_PY" "%s/record.py" "$@"\n' "$here" > "$work/py" && chmod +x "$work/py"
export REAL_PY=${REAL_PY:-$root/.venv/bin/python} PYTHONPATH="$work/tree/src:$root/tests" PY=$work/py

capture() {  # capture <file> <script> <VAR=value...>: run the script with those settings, its commands into <file>
  file=$1 script=$2; shift 2
  out=$work/out_${file%.txt}
  echo "# $* bash experiments/$script (at $COMMIT)" > "$here/$file"
  env "$@" OUT="$out" DATA=/data/nanobench RECORD="$work/record" bash "$work/tree/experiments/$script" > /dev/null
  sed -e "s#$out#{out}#g" -e "s#/data/nanobench#{data}#g" "$work/record" >> "$here/$file"
  rm "$work/record"
}

capture benchmark.txt benchmark.sh SEEDS="0 1" SLOW_SEEDS=1 STEPS=500 MAX_STEPS=4000 TRIALS=2 JOBS=1 LR_STEPS=250 \
  LR_FACTORS="1 3"
capture real_nanobench.txt real_nanobench.sh SPLITS="controller path" SEEDS="0 1" SLOW_SEEDS=1 STEPS=300 \
  MAX_STEPS=1200 VAL_EVERY=100 LR_STEPS=200 LR_FACTORS="1 10" EVAL_STRIDE=5 JOBS=1
capture real_nanobench_no_slow.txt real_nanobench.sh SPLITS=battery SEEDS=2 SLOW_SEEDS= STEPS=200 MAX_STEPS=200 \
  LR_STEPS=100 JOBS=1

study=$work/study_root
echo "# --study all --seeds 0 1 --steps 50 --trials 2 --jobs 2 --root {out} --override data.segment_s=4 \
--train-override threads=1 --eval-override eval.workers=1 --open-loop-override eval.n_samples=4 \
--closed-loop-override eval.plots=false python experiments/study/run.py --dry-run (at $COMMIT)" > "$here/study.txt"
"$REAL_PY" "$work/tree/experiments/study/run.py" --study all --seeds 0 1 --steps 50 --trials 2 --jobs 2 --root "$study" \
  --override data.segment_s=4 --train-override threads=1 --eval-override eval.workers=1 \
  --open-loop-override eval.n_samples=4 --closed-loop-override eval.plots=false --dry-run \
  | sed -e "s#$study#{out}#g" -e "s#$REAL_PY#python#g" -e "s#$work/tree#{root}#g" \
      -e "s#$(git -C "$work/tree" rev-parse --short HEAD)\(+dirty\)*#{commit}#g" \
  >> "$here/study.txt"
