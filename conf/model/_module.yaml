# The training module every trainable model runs in (aermani.training.module.ResidualLitModule, which says what each
# option does). A model's YAML extends it (defaults: [_module, config: <model>, _self_]) and states only what
# differs; the model's own settings are model.config, whose schema and defaults are the model's config dataclass.
_target_: aermani.training.module.ResidualLitModule
ema_decay: 0.999
prepare_windows: 1024
val_windows: 512                 # validation scores this many held-out windows, evenly spaced (null: all)
val_samples: 16                  # validation point estimate = mean of this many draws (probabilistic models)
val_backend: auto                # validation draws' sampler backend (diffusion; eager: the model's own loop; accel=off)
optimizer:                       # partial: the module calls it with the model's parameters
  _target_: torch.optim.Adam
  _partial_: true
  lr: 2.0e-4
scheduler: null                  # partial too (called with the optimizer), stepped every training step
