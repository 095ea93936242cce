# best.ckpt: the lowest val/rmse_norm so far. last.ckpt: the newest state, written at every validation, which is
# what an interrupted run resumes from. (ModelCheckpoint(save_last=True) on the monitored callback refreshes
# last.ckpt only when the score improves, so a resumed run could repeat steps.)
model_checkpoint:
  _target_: lightning.pytorch.callbacks.ModelCheckpoint
  dirpath: ${paths.output_dir}/checkpoints
  filename: best
  monitor: val/rmse_norm
  mode: min
  save_top_k: 1
  save_last: false
  auto_insert_metric_name: false
latest_checkpoint:
  _target_: lightning.pytorch.callbacks.ModelCheckpoint
  dirpath: ${paths.output_dir}/checkpoints
  filename: last
  monitor: null
  save_top_k: 1
  enable_version_counter: false
progress_bar:
  _target_: aermani.training.progress_bar.StepProgressBar   # steps and ETA of the whole run
