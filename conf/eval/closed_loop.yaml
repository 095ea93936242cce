# Closed-loop Table II protocol (aermani.eval.closed_loop.ClosedLoopConfig). The caller adds
# controller: (conf/controller), mission: (conf/mission) and sim: (conf/sim) next to these keys.
payloads_g: [300, 500]
speeds: [0.5, 1.0]
trials: 10
seed: 0
workers: 2
physics_hz: 400.0
control_hz: 50.0
data_hz: 100.0          # predictor frames (the models' training rate)
attitude_hz: 400.0      # inner attitude loop (rows 3-5, references held; = control_hz: none)
joint_hz: 400.0         # servo-rate arm rows (ros2_control torque mode); 50 limit-cycles (see eval/closed_loop.py)
h_prior: auto           # auto | none | nominal  (auto: nominal for the controller alone, none with a model)
prefill: zero           # Algorithm 1: H_hat = 0 until the buffer is full
initial_offset_xy_m: 0.05
initial_offset_yaw_deg: 2.0
wind: null              # null: as conf/sim says; true/false overrides sim.effects.wind
sensor_noise: null
plots: true
mp_context: fork
predictor: {}           # OnlinePredictor options: output_step, n_samples, backend
failure:
  max_tilt_deg: 90.0
  min_height: 0.05
  hard_hit_speed: 2.0
  off_path_m: 2.0
  max_wall_s: 600.0
