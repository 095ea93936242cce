# The pick-and-place mission on the figure-eight in the vertical plane through A and B (lobes climb/dive a/2).
defaults:
  - pick_place
  - _self_
path: vertical_eight
