# Closed-loop Table II protocol, flown by its runner (the schema's _target_); every setting, its default and why: the
# schema aermani.eval.closed_loop.ClosedLoopConfig.
defaults:
  - _closed_loop_schema
  - _self_

# what a trial flies with: the run's groups, composed beside the protocol
controller: ${controller}
mission: ${mission}
sim: ${sim}
predictor: ${predictor}
seed: ${seed}
