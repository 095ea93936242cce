"""The diffusion models' reverse process, fast: a lowering of the model (lowering.py, dense_core.py, taps_core.py)
run by a backend (backends/), as one fixed-batch sampler (fast.py) or as batch draws for scoring (draws.py)."""
