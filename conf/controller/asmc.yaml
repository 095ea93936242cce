# Adaptive sliding-mode controller, paper eq. (10) with Table III gains (aermani.control.asmc.ASMCConfig).
phi: [1.0, 1.0, 1.5, 1.1, 1.1, 1.0, 1.2, 1.2]
lam: [2.0, 2.0, 3.5, 1.5, 1.5, 1.2, 3.0, 3.0]
mbar: [2.0, 2.0, 2.0, 0.02, 0.02, 0.02, 0.05, 0.05]
sigma0: 0.1
nu: 2.0
varpi: 0.1
robust: scaled          # paper | per_row | scaled  (measured on the mission; see README / bench_closed_loop)
control_hz: 50.0
attitude_rates: fd      # desired roll/pitch rates: low-pass finite difference (fd) or zero
attitude_accels: zero   # desired roll/pitch accelerations: fd of the filtered rate, or zero
rate_filter_hz: 8.0
max_tilt_deg: 35.0
