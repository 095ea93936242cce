# Local dashboard: tensorboard --logdir outputs/ ; the CSV log beside it (learning_curves.png is drawn from it)
defaults:
  - csv
tensorboard:
  _target_: lightning.pytorch.loggers.TensorBoardLogger
  save_dir: ${paths.output_dir}
  name: tensorboard
  version: ""
