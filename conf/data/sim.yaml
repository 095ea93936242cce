# Simulated flight data; every key, its default and whether it enters the dataset's cache key: the schema
# aermani.data.config.DataConfig. State here only what differs.
defaults:
  - _schema
  - _self_
sim: ${sim}                     # the sim config group (conf/sim)
vehicle: ${vehicle}             # the vehicle group (conf/vehicle); the simulator flies the arm only
