# DNN baseline (Neural-Lander style): spectral-norm bounded ReLU MLP on (zeta_t, tau_{t-1}).
name: mlp
config:
  hidden: [256, 256, 256]
  spectral_norm: true
  lipschitz: 16.0               # bound on the network's Lipschitz constant
  n_power_iterations: 1
  refresh_iters: 100
ema_decay: 0.999
prepare_windows: 1024
val_windows: 512                 # validation scores this many held-out windows, evenly spaced (null: all)
val_samples: 16                  # validation point estimate = mean of this many draws (probabilistic models)
val_backend: auto                # fast-sampler backend of the validation draws (diffusion models only)
optimizer:
  _target_: torch.optim.Adam
  _partial_: true
  lr: 1.0e-3
scheduler: null
