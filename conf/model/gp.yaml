# Sparse variational GP (GPyTorch), one independent output per H component, minibatch ELBO.
name: gp
config: {}
ema_decay: 0.0
prepare_windows: 20000
optimizer:
  _target_: torch.optim.Adam
  _partial_: true
  lr: 1.0e-2
scheduler: null
