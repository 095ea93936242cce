name: open_loop
# Open-loop scoring on the validation flight windows (aermani.eval.open_loop.run_open_loop).
n_samples: 32           # samples per window for CRPS / coverage90 (probabilistic models)
point_samples: 16       # probabilistic models' point estimate: the mean of this many samples (the first of them
                        # is also scored alone: rmse_norm_1sample); diffusion is scored at H^0 and H^1 (_step1)
batch_size: 2048
window_stride: 1        # score every k-th window of the validation flight(s) (1: all; at 100 Hz and L = 10
                        # neighbouring windows share 10 of 11 frames)
benchmark: true         # also score the events and controller-shift flights (data.validation.benchmark);
                        # their CRPS / coverage90 use the point_samples draws
event_window_s: 2.0     # open_loop_events_post: windows whose current frame is within this long after an event
plots: true
