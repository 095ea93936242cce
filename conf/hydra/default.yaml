# One run = one folder under outputs/ (docs/design.md §1); multiruns too.
run:
  dir: ${paths.root_dir}/outputs/${task_name}/runs/${now:%Y-%m-%d_%H-%M-%S}_${run_name}
sweep:
  dir: ${paths.root_dir}/outputs/${task_name}/multiruns/${now:%Y-%m-%d_%H-%M-%S}
  subdir: ${hydra.job.num}_${run_name}   # each job's overrides are in <subdir>/.hydra/overrides.yaml
job:
  chdir: false
job_logging:
  handlers:
    file:
      filename: ${hydra:runtime.output_dir}/${task_name}.log
# A multirun's swept keys are checked (and hparams_search=optuna given the model's space) before its first job; it
# ends with summary.md / summary.csv in its sweep folder: one row per job, its overrides, its scores.
callbacks:
  sweep_params:
    _target_: aermani.sweep_params.SweepParams
  sweep_summary:
    _target_: aermani.eval.sweep_summary.SweepSummary
