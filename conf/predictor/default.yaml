# How an evaluation runs the checkpoint's predictor (docs/design.md §7); every option and its default: the schema
# aermani.runtime.predictor_options.PredictorOptions. E.g. predictor.backend=eager, predictor.inference=ddim.
defaults:
  - _schema
  - _self_
