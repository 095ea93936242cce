# @package _global_
# python train.py -m hparams_search=optuna  (needs the `sweep` extra)
defaults:
  - override /hydra/sweeper: optuna
task_name: optuna
optimized_metric: val/rmse_norm
hydra:
  mode: MULTIRUN
  sweeper:
    _target_: hydra_plugins.hydra_optuna_sweeper.optuna_sweeper.OptunaSweeper
    direction: minimize
    n_trials: 20
    n_jobs: 1
    sampler:
      _target_: optuna.samplers.TPESampler
      seed: 0
    params:
      model.optimizer.lr: interval(1e-4, 2e-3)
      model.config.embed_dim: choice(16, 32, 64)
      window.history: choice(5, 10, 20)
