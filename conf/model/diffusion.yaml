# DroneDiffusion baseline: the same denoiser conditioned on (zeta_t, tau_{t-1}) only, no regime.
name: diffusion
config:
  num_train_timesteps: 20
ema_decay: 0.999
prepare_windows: 1024
optimizer:
  _target_: torch.optim.Adam
  _partial_: true
  lr: 2.0e-4
scheduler: null
