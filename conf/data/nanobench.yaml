# NanoBench Crazyflie 2.1 flights (BSD-3; src/aermani/data/nanobench.py): python train.py data=nanobench
#   data.path=<a copy of the release: a folder of its CSVs, gzip or plain, with their *_metadata.yaml> data.split=path
# Every log under path is one flight; the split (data/nanobench_splits.py) names its training flights, the ones held
# out of them for validation, and the test flights that evaluate.py eval=open_loop scores.
defaults:
  - sim
  - _self_
source: nanobench
# data.log_hz is the Vicon rows' rate (the loader checks every flight against it).
path: ???                       # a folder of NanoBench logs
split: path                     # path | speed | controller | battery
vehicle: crazyflie              # the logs are a Crazyflie's: its nominal model (conf/vehicle) turns PWM into tau
