# Adaptive sliding-mode controller, paper eq. (10) with Table III gains; every setting, its default and why it was
# chosen: aermani.control.asmc.ASMCConfig. State here only what differs.
defaults:
  - _schema
  - _self_
