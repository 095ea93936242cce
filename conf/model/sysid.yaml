# SysID: sequentially thresholded least squares over a polynomial + trigonometric library (closed form).
name: sysid
config:
  degree: 2
  threshold: 0.02               # STLSQ threshold
  alpha: 0.001                  # ridge
  max_iter: 20
  trig: true
ema_decay: 0.0
prepare_windows: 60000
val_windows: 512                 # validation scores this many held-out windows, evenly spaced (null: all)
val_samples: 16                  # validation point estimate = mean of this many draws (probabilistic models)
val_backend: auto                # fast-sampler backend of the validation draws (diffusion models only)
optimizer: null
scheduler: null
