# Parallel jobs on one machine: python train.py -m hydra/launcher=local_parallel model=mlp,gp
# Needs the `sweep` extra (pip install -e '.[sweep]').
defaults:
  - joblib
n_jobs: 2
