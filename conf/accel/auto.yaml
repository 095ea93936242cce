# accel=auto, the default: every speed setting as configured, the fastest forms that run here (the same functions as
# the reference; aermani.accel.switch)
defaults:
  - _schema
  - _self_
