# SysID: sequentially thresholded least squares over a polynomial + trigonometric library (closed form).
name: sysid
config:
  degree: 2
  threshold: 0.02               # STLSQ threshold
  alpha: 0.001                  # ridge
  max_iter: 20
  trig: true
ema_decay: 0.0
prepare_windows: 60000
optimizer: null
scheduler: null
