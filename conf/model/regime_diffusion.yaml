# The method: TCN regime encoder + conditional temporal U-Net DDPM, trained jointly (paper II-D).
# Ablations: model.config.num_train_timesteps (K), model.config.embed_dim (regime size), window.history (L).
name: regime_diffusion
config:
  embed_dim: 32                  # regime descriptor size
  encoder_channels: 64
  encoder_pool: mean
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
ema_decay: 0.999
prepare_windows: 1024
optimizer:
  _target_: torch.optim.Adam
  _partial_: true
  lr: 2.0e-4
scheduler: null
