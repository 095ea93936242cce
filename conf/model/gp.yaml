# Sparse variational GP (GPyTorch), one independent output per H component, minibatch ELBO
# (aermani.models.gp_config.GPConfig). The inducing points' rule is stated there: model.config.inducing_init,
# kmeans_iters and learn_inducing on prepare_windows training windows.
defaults:
  - _module
  - config: gp
  - _self_
name: gp
ema_decay: 0.0
prepare_windows: 20000
optimizer:
  lr: 1.0e-2
