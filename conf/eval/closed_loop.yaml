# Closed-loop Table II protocol; every setting, its default and why: the schema
# aermani.eval.closed_loop.ClosedLoopSettings. evaluate.py flies it with the controller, mission, sim and predictor
# groups composed beside it.
defaults:
  - _closed_loop_schema
  - _self_
