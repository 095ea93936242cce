# DroneDiffusion baseline: the same denoiser conditioned on (zeta_t, tau_{t-1}) only, no regime
# (aermani.models.diffusion_config.DiffusionConfig).
defaults:
  - _module
  - config: diffusion
  - _self_
name: diffusion
optimizer:
  fused: true                    # one kernel for every weight's update (the same math as foreach)
