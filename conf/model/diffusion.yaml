# DroneDiffusion baseline: the same denoiser conditioned on (zeta_t, tau_{t-1}) only, no regime.
name: diffusion
config:
  num_train_timesteps: 20        # K
  beta_schedule: squaredcos_cap_v2
  down_dims: [32, 64]            # U-Net widths; S must divide by 2**(len-1)
  kernel_size: 3
  groups: 8
  cond_dim: 64
  time_dim: 32
  depth: 1
  mid_blocks: 0
  inference: ddpm                # ddpm | ddim
  inference_steps: null          # null = K; fewer with ddim
  predict_samples: 1             # point estimate = mean of this many samples
  clip_sample: true
  clip_sample_range: 4.0
  train_path: fused              # reference | fast | fused: the same loss and gradients, fused = models/fused_ops
                                 # (C++ kernels, the fastest on CPU: docs/profile_training.md); it runs the
                                 # reference layers, with one warning, where no C++ compiler builds them or off CPU
ema_decay: 0.999
prepare_windows: 1024
val_windows: 512                 # validation scores this many held-out windows, evenly spaced (null: all)
val_samples: 16                  # validation point estimate = mean of this many draws (1 draw also logged)
val_backend: auto                # fast-sampler backend for the validation draws (runtime.backends)
optimizer:
  _target_: torch.optim.Adam
  _partial_: true
  lr: 2.0e-4
  fused: true                    # one kernel for every weight's update (0.4 ms, against 1.1 ms foreach; same math)
scheduler: null
