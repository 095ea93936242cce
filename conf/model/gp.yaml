# Sparse variational GP (GPyTorch), one independent output per H component, minibatch ELBO
# (aermani.models.gp_config.GPConfig). The inducing points' rule is stated there: model.config.inducing_init,
# kmeans_iters and learn_inducing on prepare_windows training windows drawn uniformly at random without replacement
# (seeded by data.split_seed; every window below that: a fixed cost at any data size), 128 per component by k-means;
# so is q(u)'s (variational=optimal: the closed-form optimum from the last refresh_batches training batches, every
# refresh_every steps). Adam 5e-2 moves the kernel, mean, noise and inducing inputs.
defaults:
  - _module
  - config: gp
  - _self_
name: gp
ema_decay: 0.0
prepare_windows: 20000
optimizer:
  lr: 5.0e-2
