# SysID: sequentially thresholded least squares over a polynomial + trigonometric library, fitted in closed form
# (aermani.models.sysid_config.SysIDConfig).
defaults:
  - _module
  - config: sysid
  - _self_
name: sysid
ema_decay: 0.0
prepare_windows: 60000
optimizer: null
