# Open-loop scoring on the validation flight windows (paper Table I); every setting and its default: the schema
# aermani.eval.open_loop.OpenLoopConfig.
defaults:
  - _open_loop_schema
  - _self_
