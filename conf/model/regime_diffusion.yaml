# The method: TCN regime encoder + conditional temporal U-Net DDPM, trained jointly (paper II-D): the DroneDiffusion
# denoiser of diffusion.yaml, whose every key it inherits, conditioned on a regime descriptor as well
# (aermani.models.diffusion_config.RegimeDiffusionConfig).
# Ablations: model.config.num_train_timesteps (K), model.config.embed_dim (regime size), window.history (L).
defaults:
  - diffusion
  - override config: regime_diffusion
  - _self_
name: regime_diffusion
