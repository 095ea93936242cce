# The pick-and-place mission on a horizontal circle of radius |A| through A and B (start a quarter turn from A).
defaults:
  - pick_place
  - _self_
path: circle
