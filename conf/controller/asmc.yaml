# Adaptive sliding-mode controller, paper eq. (10) with Table III gains (aermani.control.asmc.ASMCConfig).
phi: [1.0, 1.0, 1.5, 1.1, 1.1, 1.0, 1.2, 1.2]
lam: [2.0, 2.0, 3.5, 1.5, 1.5, 1.2, 3.0, 3.0]
mbar: [2.0, 2.0, 2.0, 0.02, 0.02, 0.02, 0.05, 0.05]
sigma0: 0.1
nu: 2.0
varpi: 0.1
gain_units: normalized  # normalized: Lambda, sigma0 in normalized actuator units (1 = full scale) x full_scale;
                        # si: Table III as SI numbers (paper-literal; fails the mission: docs/decisions.md)
full_scale: [5.0, 8.27, 0.971, 1.0]  # SI per normalized unit [position N, roll/pitch N m, yaw N m, joint N m];
                        # roll/pitch/yaw: the mixer's physical limits; position, joint: by measurement (decisions.md)
robust: paper           # paper (eq. 10 exactly) | per_row | scaled; why paper: docs/decisions.md
control_hz: 50.0
attitude_rates: fd      # desired roll/pitch rates: low-pass finite difference (fd) or zero
attitude_accels: fd     # desired roll/pitch accelerations: fd of the filtered rate, or zero
rate_filter_hz: 2.0     # low-pass on the fd tilt rates (8 Hz fails flights: docs/decisions.md)
max_tilt_deg: 35.0
integral: false         # integral action: tau -= Lambda Ki int(s) dt (conf/controller/asmc_integral.yaml turns it on)
ki: [0.5, 0.5, 0.5, 0.5, 0.5, 0.5, 0.5, 0.5]  # [1/s] per row; 0 leaves a row without integral action
integral_limit: 2.0     # anti-windup: |Lambda Ki int(s)| <= 2 normalized (full-scale) units per row
