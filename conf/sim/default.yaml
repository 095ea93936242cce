# The simulator: every parameter, its unit and default is in the schema aermani.sim.params.SimParams; state here
# only what differs. Build with AerialManipulatorSim(SimParams.from_dict(cfg.sim)).
defaults:
  - _schema
  - _self_
