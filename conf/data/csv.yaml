# Real flight logs in the CSV schema of src/aermani/data/logs.py: python train.py data=csv data.path=/logs/flights
# One flight per file; H is computed from chi_dot with the derivative below (per segment).
defaults:
  - sim
  - _self_
source: csv
path: ???                       # a CSV file or a folder of *.csv
validation_path: null           # CSV file/folder of the open-loop validation flight; null: held-out segments
log_hz: 100                     # the logs' sample rate (checked against the t column)
control_hz: 100
physics_hz: 400
