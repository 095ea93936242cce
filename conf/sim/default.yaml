# Simulator parameters; schema aermani.sim.params.SimParams, whose defaults these equal (tests/test_config_schema.py).
# Build with: AerialManipulatorSim(SimParams.from_dict(cfg.sim)). SI units; angles in rad.
physics_hz: 400.0          # physics steps per second (log/control rates must divide it: conventions.check_rate_divides)
gravity: 9.81
solver_iterations: 10
latency_steps: 4           # command delay in physics steps, used when effects.latency is true
aero_every: 4              # physics steps between refreshes of drag / ground effect / downwash geometry / damping
vehicle:
  base_mass: 2.45          # frame + battery + electronics; with the 0.55 kg arm the system weighs 3.0 kg
  base_inertia: [0.035, 0.035, 0.06]
  arm_length: 0.325        # X configuration, centre to rotor axis
  rotor_radius: 0.178      # 14-inch propellers
  rotor_height: 0.05       # rotor plane above the base COM
  yaw_torque_coeff: 0.027  # kQ/kT [m]
  max_motor_thrust: 17.985 # [N] per rotor: hover with 300 g payload = 45 % of max total thrust
  motor_time_constant: 0.03
  gear_height: 0.35        # landing-gear feet below the base COM (rest height of the base)
arm:
  mount_offset: 0.08
  link_lengths: [0.18, 0.18]
  link_masses: [0.25, 0.2]
  gripper_mass: 0.1
  gripper_length: 0.05
  torque_limit: 3.0        # [N m] XM430-W210 class
  armature: [0.03, 0.045]     # reflected servo inertia [kg m^2] (see sim/params.py)
  joint_damping: 0.02
  joint_limit: 2.6
aero:
  drag_linear: [0.3, 0.3, 0.2]
  drag_quadratic: [0.03, 0.03, 0.12]
  downwash_coeff: 0.4
  downwash_width: 1.0
  ground_effect_min_ratio: 0.5
  wind_mean: [0.0, 0.0, 0.0]
  gust_std: 0.5
  gust_time_constant: 2.0
sensors:
  position_std: 0.001
  velocity_std: 0.01
  attitude_std: 0.003
  rate_std: 0.01
  joint_std: 0.0015
  joint_rate_std: 0.02
payload:
  max_mass: 0.5
  size: 0.04
effects:
  drag: true
  downwash: true
  ground_effect: true
  wind: false
  sensor_noise: true
  latency: false
