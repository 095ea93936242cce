# Simulated flight data (paper "Data Collection" / "Model Validation"); see src/aermani/data/{collect,dataset}.py.
# Generated on first use and cached under <root>/<hash of every generating key below + the sim parameters>.
# Keys marked (serving) do not enter the cache key. Schema: aermani.data.config.DataConfig (tests/test_config_schema.py
# keeps its defaults equal to these values; types and unknown keys are checked before any work).
source: sim
root: outputs/datasets          # relative: from $AERMANI_ROOT if set, else the working directory
seed: 0
log_hz: 100                     # samples on disk; control_hz must be a multiple
control_hz: 100                 # PID cascade rate; physics_hz must be a multiple
physics_hz: 400                 # overrides sim.physics_hz
payloads_g: [0, 200, 400]       # one training flight per payload condition
flight_s: 300                   # per condition: 3 x 5 min at 100 Hz = 90,000 samples
segment_s: 10                   # train/val split unit; windows never cross a segment
chunks_per_flight: 1            # >1: fly each condition as independent sub-flights (balances the pool)
processes: 2                    # worker processes for the flights (serving: results do not depend on it)
validation:                     # open-loop validation flight: lemniscate, payload attached throughout
  payload_g: 100
  duration_s: 60
  trajectory: {kind: lemniscate}
  benchmark:                    # extra open-loop flights (data/benchmark.py), cached apart: not in the key above
    events:                     # the training family (trajectory: null = the trajectory section below), PID,
      duration_s: 120           # grasps and releases of masses not in payloads_g, attached in turn
      payloads_g: [100, 300]
      first_s: [3.0, 6.0]       # first grasp, then toggle every hold_s (uniform ranges)
      hold_s: [5.0, 10.0]
      trajectory: null
    shift:                      # the lemniscate above with its payload, flown by the closed loop's ASMC, not the PID
      duration_s: 60
      payload_g: null           # null = validation.payload_g
      trajectory: null          # null = validation.trajectory
      prior: nominal            # ASMC's H_hat: nominal (first-principles prior, the controller-alone row) | zero
      controller: {}            # ASMCConfig overrides (control/asmc.py); control_hz = the data control_hz
derivative:                     # chi_ddot for H = tau - Mbar chi_ddot, per segment (labels.py; Mbar the vehicle's)
  method: savgol                # savgol | central
  window: 21                    # 0.21 s at 100 Hz; see labels.py for the measured label noise
  order: 3
events:                         # pick-and-drop: attach after first_s, then toggle every hold_s (uniform ranges)
  enabled: true
  first_s: [3.0, 10.0]
  hold_s: [5.0, 20.0]
trajectory:                     # control/trajectories.py RandomSinusoidTrajectory kwargs
  kind: random
  n_terms: 3
  freq_hz: [0.03, 0.25]
  angle_freq_hz: [0.03, 0.2]
  blend_s: 4.0
  min_speed_bound: 1.8
pid: {}                         # PIDCascade kwargs (control/pid.py defaults)
sim: ${sim}                      # the sim config group (conf/sim); null = SimParams defaults
vehicle: ${vehicle}              # the vehicle group (conf/vehicle); the simulator flies the arm only
oracle_inputs: []               # (serving) per-sample fields given to the model as extra frame inputs: vbat (real
                                # logs), payload_mass, attached (the regime outright: reference rows, open loop only)
val_fraction: 0.2               # (serving) share of training segments held out for validation
split_seed: null                # (serving) null = seed
batch_size: 256                 # (serving)
num_workers: 0                  # (serving)
regenerate: false               # (serving) true: rebuild the cached dataset and replace it atomically
