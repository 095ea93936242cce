# SysID: sequentially thresholded least squares over a polynomial + trigonometric library, fitted in closed form
# (aermani.models.sysid_config.SysIDConfig). Its rule at any data size: the library matrix of prepare_windows training
# windows drawn uniformly at random without replacement (seeded by data.split_seed; every window below that), so
# the fit's memory and time stay those of 60k windows however long the flights.
defaults:
  - _module
  - config: sysid
  - _self_
name: sysid
ema_decay: 0.0
prepare_windows: 60000
optimizer: null
