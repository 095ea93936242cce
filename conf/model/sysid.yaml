# SysID: sequentially thresholded least squares over a polynomial + trigonometric library (closed form).
name: sysid
config: {}
ema_decay: 0.0
prepare_windows: 60000
optimizer: null
scheduler: null
