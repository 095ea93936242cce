# Weights & Biases, offline by default (no account needed): `wandb sync <run dir>/wandb/offline-run-*` uploads.
wandb:
  _target_: lightning.pytorch.loggers.WandbLogger
  _convert_: all                 # plain dicts/lists: wandb.init cannot read an OmegaConf `config:` or `tags:`
  project: aermani
  name: ${run_name}
  save_dir: ${paths.output_dir}
  offline: true
  log_model: false
  group: ${task_name}            # a study: logger.wandb.group=<study> (experiments/plans/study.py sets it)
  tags: ["${task_name}", "${run_name}"]   # train|eval and the model or evaluation: filters on the W&B page
  job_type: ${oc.select:eval.name,train}   # train, or the evaluation (open_loop / closed_loop); the study says eval
