# Linear floor: closed-form ridge regression (aermani.models.linear), fitted once on every training window.
name: linear
config:
  inputs: frame                 # frame: (zeta_t, tau_{t-1}) only | window: all L+1 frames flattened
  alpha: 1.0e-4                 # ridge penalty per window on the normalized weights (0: plain least squares)
ema_decay: 0.0
prepare_windows: 1000000        # above the training-set size (~72k windows by default): the fit sees them all
val_windows: 512                 # validation scores this many held-out windows, evenly spaced (null: all)
val_samples: 16                  # validation point estimate = mean of this many draws (probabilistic models)
val_backend: auto                # fast-sampler backend of the validation draws (diffusion models only)
optimizer: null
scheduler: null
