# Real flight logs in the CSV schema of src/aermani/data/logs.py: python train.py data=csv data.path=/logs/flights
# One flight per file; H is computed from chi_dot with data.derivative (per segment); data.log_hz is the logs' rate.
defaults:
  - sim
  - _self_
source: csv
path: ???
