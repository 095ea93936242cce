# Sparse variational GP (GPyTorch), one independent output per H component, minibatch ELBO
# (aermani.models.gp_config.GPConfig).
defaults:
  - _module
  - config: gp
  - _self_
name: gp
ema_decay: 0.0
prepare_windows: 20000
optimizer:
  lr: 1.0e-2
