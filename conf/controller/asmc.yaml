# Adaptive sliding-mode controller, paper eq. (10) with Table III gains (aermani.control.asmc.ASMCConfig).
phi: [1.0, 1.0, 1.5, 1.1, 1.1, 1.0, 1.2, 1.2]
lam: [2.0, 2.0, 3.5, 1.5, 1.5, 1.2, 3.0, 3.0]
mbar: [2.0, 2.0, 2.0, 0.02, 0.02, 0.02, 0.05, 0.05]
sigma0: 0.1
nu: 2.0
varpi: 0.1
gain_units: normalized  # normalized: Lambda, sigma0 in PX4-style normalized actuator units (1 = full scale) x full_scale;
                        # si: Table III numbers used as-is in SI (paper-literal; measured: fails the mission)
full_scale: [5.0, 8.27, 0.971, 1.0]  # SI per normalized unit [position N, roll/pitch N m, yaw N m, joint N m];
                        # roll/pitch/yaw = the mixer's physical limits (2 d f_max, 2 kQ/kT f_max); position and joint
                        # chosen by measurement (72 N / 3 N m over-stiffen: outer loop faster than the tilt loop;
                        # arm 400 Hz loop marginal at dt Kd / J_min ~ 1.9). null: all physical (actuator_full_scale)
robust: paper           # paper | per_row | scaled. Measured, controller alone, 10 trials/cell (bench_closed_loop, commit aa6b0f5):
                        # paper 0.143/0.133/0.208/0.185 m, per_row 0.161/0.147/0.234/0.206, scaled 0.166/0.152/0.242/0.213,
                        # all 0/40 failures; so the paper's exact law is the default (with gain_units=si every variant fails 40/40)
control_hz: 50.0
attitude_rates: fd      # desired roll/pitch rates: low-pass finite difference (fd) or zero
attitude_accels: fd     # desired roll/pitch accelerations: fd of the filtered rate, or zero
rate_filter_hz: 2.0     # low-pass on the fd tilt rates. Measured, controller alone, 10 trials/cell, seeds 0-9 (bench_closed_loop):
                        # 8 Hz fails 6/10 (300 g) and 1/10 (500 g) at 1.0 m/s, 2 Hz 0/10 and 3/10; 0.5 m/s RMSE 0.189->0.166,
                        # 0.266->0.242 m. With the trained MLP (2 trials/cell) 8 Hz fails 500 g 1.0 m/s 2/2, 2 Hz flies all cells
max_tilt_deg: 35.0
integral: false         # integral action: tau -= Lambda Ki int(s) dt (conf/controller/asmc_integral.yaml turns it on)
ki: [0.5, 0.5, 0.5, 0.5, 0.5, 0.5, 0.5, 0.5]  # [1/s] per row; 0 leaves a row without integral action
integral_limit: 2.0     # anti-windup: |Lambda Ki int(s)| <= 2 normalized (full-scale) units per row
