name: closed_loop
# Closed-loop Table II protocol (aermani.eval.closed_loop.ClosedLoopConfig: the same defaults, checked by
# tests/test_config_schema.py). The caller adds controller: (conf/controller), mission: (conf/mission) and
# sim: (conf/sim) next to these keys.
payloads_g: [300, 500]
speeds: [0.5, 1.0]      # metric names keep the full value: p300_v0.75
trials: 10
seed: 0                 # trial i of a cell flies seed + i
workers: 2
physics_hz: 400.0
control_hz: 50.0
data_hz: 100.0          # predictor frames (the models' training rate)
attitude_hz: 400.0      # inner attitude loop (rows 3-5, references held; = control_hz: none)
joint_hz: 400.0         # servo-rate arm rows (ros2_control torque mode); 50 limit-cycles (see eval/closed_loop.py)
h_prior: auto           # auto | none | nominal  (auto: nominal for the controller alone, none with a model)
prefill: nominal        # zero: Algorithm 1 (H_hat = 0 until the buffer is full; measured: cannot hold the vehicle);
                        # nominal: H_nom until the buffer is full and z >= prefill_min_z (eval/handover.py)
prefill_min_z: 0.8      # [m] the floor of the training flights
h_filter_hz: 2.0        # low-pass on the learned H_hat (null: none); measured 0.054 m vs 0.90 m unfiltered
frame_tau: last         # last | mean (command averaged over the frame interval; measured: not needed)
# What each trial seed draws (eval/trial_conditions.py):
initial_offset_xy_m: 0.05    # start offset x, y ~ N(0, 0.05^2) m each
initial_offset_yaw_deg: 2.0  # start yaw ~ N(0, 2^2) deg
wind: true              # wind on (null: as conf/sim says): mean + Ornstein-Uhlenbeck gusts (sim.aero time constant)
wind_mean_max_ms: 1.0   # mean wind horizontal, heading ~ U(0, 360) deg, speed ~ U(0, 1.0) m/s, + sim.aero.wind_mean
gust_std_ms: [0.25, 0.75]  # gust std per axis ~ U(0.25, 0.75) m/s; the gust path is the sim's seeded draw
sensor_noise: true      # sensor noise on (null: as conf/sim says), the sim's seeded draw with conf/sim's std
plots: true
progress: true          # progress bar with ETA on stderr, one line per finished cell
mp_context: fork
predictor:              # OnlinePredictor options: output_step, n_samples, backend, clip_frames_std, clip_h_std
  clip_frames_std: 4.0  # input guard: normalized frame features clipped to +-4 training std (measured: needed)
failure:
  max_tilt_deg: 90.0
  min_height: 0.05
  hard_hit_speed: 2.0
  off_path_m: 2.0
  max_wall_s: 600.0
