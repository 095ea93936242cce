# The paper's ASMC with integral action on s, same gains otherwise: the controller-alone row that also removes the
# static bias (payload weight, mean wind). evaluate.py model=none controller=asmc_integral eval=closed_loop
defaults:
  - asmc
  - _self_
integral: true
