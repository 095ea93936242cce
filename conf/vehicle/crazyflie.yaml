# Bitcraze Crazyflie 2.x nano-quadrotor, as flown in the NanoBench release (BSD-3; Ullah and Baca, arXiv:2603.09908):
# no joints (the schema's default), chi = (x, y, z, roll, pitch, yaw) in R^6. Schema: aermani.vehicle.VehicleConfig.
# Sources named per value:
#   [NB]  NanoBench release loader (github.com/syediu/nanobench-iros2026, commit 0ae7d68): take-off mass 0.027 kg.
#   [F15] J. Förster, "System Identification of the Crazyflie 2.0 Nano Quadrocopter", BSc thesis, IDSC,
#         ETH Zurich, August 2015 (report IDSC-RD-MDH-04): inertia, thrust, rotor-speed and torque maps.
#   [BC]  Bitcraze crazyflie-firmware, power_distribution (CRAZYFLIE_ARM_LENGTH, THRUST_TO_TORQUE_m), whose
#         comment names [F15] as the origin of its constants; and Bitcraze crazyflie-simulation (kT).
defaults:
  - _schema
  - _self_
name: crazyflie
# Mbar = diag(m, m, m, Jxx, Jyy, Jzz): the rigid body's own mass and principal inertia, as the arm's Mbar holds
# the vehicle's nominal mass and inertia (docs/decisions.md, "Crazyflie Mbar"). m [NB]; J diagonal [F15].
mbar: [0.027, 0.027, 0.027, 1.6571710e-5, 1.6655602e-5, 2.9261652e-5]
# Nominal actuation, read by the data sources that turn logged motor commands into tau (data/nanobench*.py).
# Keys (all SI; u is a motor's 16-bit PWM command 0..pwm_max; polynomials list coefficients c0, c1, c2, ... of
# c0 + c1 u + c2 u^2 + ...):
actuation:
  mass: 0.027                     # [kg] take-off mass [NB]
  inertia: [1.6571710e-5, 1.6655602e-5, 2.9261652e-5]   # [kg m^2] principal Jxx, Jyy, Jzz [F15]
  inertia_offdiag: [0.830806e-6, 0.718277e-6, 1.800197e-6]  # [kg m^2] Jxy, Jxz, Jyz [F15] (ignored by Mbar)
  arm_length: 0.046               # [m] centre to each motor axis [BC]; motors sit at 45 deg to the body axes (X)
  motor_positions:                # [m] body frame (x forward, y left), order M1..M4 [BC]: front-right,
    - [0.0325269, -0.0325269]     # back-right, back-left, front-left; = arm_length * (+-1, +-1) / sqrt(2)
    - [-0.0325269, -0.0325269]
    - [-0.0325269, 0.0325269]
    - [0.0325269, 0.0325269]
  pwm_max: 65535                  # full-scale PWM command (the logs' motor_motor_m1..m4 columns)
  pwm_to_thrust: [5.484560e-4, 1.032633e-6, 2.130295e-11]  # [N] per motor f(u), fitted on a load cell [F15];
  #                                 measured near full battery: at lower voltage a PWM value gives less thrust
  pwm_to_speed: [380.8359, 0.04076521]   # [rad/s] rotor speed omega(u) [F15]
  thrust_to_torque: [1.563383e-5, 0.005964552]  # [N m] per motor yaw reaction torque q(f) = c0 + c1 f [F15]
  motor_yaw_sign: [-1, 1, -1, 1]  # sign of each rotor's reaction torque about body +z, M1..M4: from the NanoBench
  #                                 logs' yaw acceleration (docs/decisions.md, "Nominal actuation")
  kT: 1.28192e-8                  # [N/(rad/s)^2] f = kT omega^2 [BC simulation]; [F15]'s own f(u)/omega(u)^2
  #                                 ranges 1.7e-8 .. 2.1e-8 over the PWM range: the PWM map, not kT, gives tau
  kQ: 7.64607e-11                 # [N m/(rad/s)^2] q = kQ omega^2 = kT * 0.005964552 ([F15] torque/thrust slope)
