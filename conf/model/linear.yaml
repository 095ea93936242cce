# Linear floor: closed-form ridge regression (aermani.models.linear_config.LinearConfig), fitted once on every
# training window.
defaults:
  - _module
  - config: linear
  - _self_
name: linear
ema_decay: 0.0
prepare_windows: 1000000        # above the training-set size (~72k windows by default): the fit sees them all
optimizer: null
