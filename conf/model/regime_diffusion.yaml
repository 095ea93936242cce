# The method: TCN regime encoder + conditional temporal U-Net DDPM, trained jointly (paper II-D).
# Ablations: model.config.num_train_timesteps (K), model.config.embed_dim (regime size), window.history (L).
name: regime_diffusion
config:
  num_train_timesteps: 20
  embed_dim: 32
ema_decay: 0.999
prepare_windows: 1024
optimizer:
  _target_: torch.optim.Adam
  _partial_: true
  lr: 2.0e-4
scheduler: null
