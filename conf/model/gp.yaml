# Sparse variational GP (GPyTorch), one independent output per H component, minibatch ELBO.
name: gp
config:
  num_inducing: 256
  kernel: matern52               # rbf | matern12 | matern32 | matern52
  inducing_init: kmeans
  kmeans_iters: 15
  noise_init: 0.1
  seed: 0
ema_decay: 0.0
prepare_windows: 20000
val_windows: 512                 # validation scores this many held-out windows, evenly spaced (null: all)
val_samples: 16                  # validation point estimate = mean of this many draws (probabilistic models)
val_backend: auto                # fast-sampler backend of the validation draws (diffusion models only)
optimizer:
  _target_: torch.optim.Adam
  _partial_: true
  lr: 1.0e-2
scheduler: null
