# DNN baseline (Neural-Lander style): spectral-norm bounded ReLU MLP on (zeta_t, tau_{t-1})
# (aermani.models.mlp_config.MLPConfig).
defaults:
  - _module
  - config: mlp
  - _self_
name: mlp
optimizer:
  lr: 1.0e-3
