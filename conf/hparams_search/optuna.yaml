# @package _global_
# python train.py -m hparams_search=optuna [model=NAME]  (needs the `sweep` extra). The search space is the chosen
# model family's, below; a key the model lacks is refused before the first trial (aermani.sweep_params).
defaults:
  - override /hydra/sweeper: optuna
task_name: optuna
optimized_metric: val/rmse_norm
search_spaces:                 # Optuna's syntax: interval(lo, hi), tag(log, interval(...)), choice(a, b, ...)
  regime_diffusion:            # learning rate, regime embedding size, history length L
    model.optimizer.lr: tag(log, interval(1e-4, 2e-3))
    model.config.embed_dim: choice(16, 32, 64)
    window.history: choice(5, 10, 20)
  diffusion:                   # learning rate, conditioning width, L
    model.optimizer.lr: tag(log, interval(1e-4, 2e-3))
    model.config.cond_dim: choice(32, 64, 128)
    window.history: choice(5, 10, 20)
  mlp:                         # learning rate, Lipschitz bound, L
    model.optimizer.lr: tag(log, interval(1e-4, 3e-3))
    model.config.lipschitz: choice(4.0, 16.0, 64.0)
    window.history: choice(5, 10, 20)
  gp:                          # learning rate, inducing points, kernel
    model.optimizer.lr: tag(log, interval(1e-3, 3e-2))
    model.config.num_inducing: choice(128, 256, 512)
    model.config.kernel: choice(rbf, matern32, matern52)
  gpt2:                        # learning rate, width, depth, L
    model.optimizer.lr: tag(log, interval(1e-4, 1e-3))
    model.config.n_embd: choice(32, 64, 128)
    model.config.n_layer: choice(1, 2, 4)
    window.history: choice(5, 10, 20)
  linear:                      # closed form, no learning rate: ridge penalty, inputs, L
    model.config.alpha: tag(log, interval(1e-6, 1e-1))
    model.config.inputs: choice(frame, window)
    window.history: choice(5, 10, 20)
  sysid:                       # closed form: sparsity threshold, ridge penalty, polynomial degree
    model.config.threshold: tag(log, interval(5e-3, 1e-1))
    model.config.alpha: tag(log, interval(1e-5, 1e-1))
    model.config.degree: choice(1, 2)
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
    params: null               # the chosen family's from search_spaces (aermani.sweep_params)
