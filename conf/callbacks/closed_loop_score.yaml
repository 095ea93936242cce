# The default callbacks and a closed-loop score of the current weights every few validations (val/closed_loop_rmse,
# aermani.training.closed_loop_score.ClosedLoopScore), with the checkpoint of its lowest score:
#   python train.py callbacks=closed_loop_score callbacks.closed_loop_score.every_n_validations=2
defaults:
  - default
  - /eval@closed_loop_score.runner: closed_loop    # Table II's protocol and runner, as evaluate.py flies it...
  - /controller@closed_loop_score.runner.controller: asmc
  - /mission@closed_loop_score.runner.mission: pick_place
  - /predictor@closed_loop_score.runner.predictor: default
  - _self_

closed_loop_score:
  _target_: aermani.training.closed_loop_score.ClosedLoopScore
  _recursive_: false        # the callback builds its runner itself (a bad setting: one line naming it)
  every_n_validations: 4
  vehicle: ${data.vehicle}  # the closed loop flies the simulated arm: another vehicle's data is refused
  runner:                   # ... smaller: one cell, two trials, in the training process
    payloads_g: [500]
    speeds: [1.0]
    trials: 2
    workers: 1
    plots: false
    progress: false
closed_loop_best:
  _target_: lightning.pytorch.callbacks.ModelCheckpoint
  dirpath: ${paths.output_dir}/checkpoints
  filename: closed_loop_best
  monitor: val/closed_loop_rmse
  mode: min
  save_top_k: 1
  auto_insert_metric_name: false
