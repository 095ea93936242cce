# Linear floor: closed-form ridge regression (aermani.models.linear_config.LinearConfig), fitted once on up to
# prepare_windows training windows (every one below that; above it a uniform random draw, seeded by data.split_seed),
# streamed in blocks of model.config.fit_block into summed normal equations.
defaults:
  - _module
  - config: linear
  - _self_
name: linear
ema_decay: 0.0
prepare_windows: 1000000        # above the paper's (~72k windows) and 10x's (~0.72M) sets: the fit sees them all
optimizer: null
