# Open-loop scoring on the validation flight windows (paper Table I), by its runner (the schema's _target_); every
# setting and its default: the schema aermani.eval.open_loop.OpenLoopConfig.
defaults:
  - _open_loop_schema
  - _self_

# what it scores with: the run's groups, composed beside the protocol
data: ${data}
window: ${window}
predictor: ${predictor}
seed: ${seed}
