# Reduced CPU budget: a useful model on a 2-core CPU (see experiment=paper for the paper's 50k steps).
_target_: lightning.Trainer
accelerator: cpu
devices: 1
max_steps: 3000
max_epochs: -1
val_check_interval: 500
check_val_every_n_epoch: null
limit_val_batches: null         # all (null: Lightning says nothing); the validation subset is model.val_windows
log_every_n_steps: 25
gradient_clip_val: 1.0
num_sanity_val_steps: 0
enable_model_summary: false
deterministic: false
