name: open_loop
# Open-loop scoring on the validation flight windows (aermani.eval.open_loop.run_open_loop).
n_samples: 32           # samples per window for CRPS / coverage90 (probabilistic models)
batch_size: 2048
plots: true
