# Autoregressive GPT-2 (HF GPT2Model from a GPT2Config, no downloaded weights) over per-step tokens.
name: gpt2
config:
  n_layer: 2
  n_embd: 64
  n_head: 4
  dropout: 0.0
  attn_implementation: sdpa
ema_decay: 0.999
prepare_windows: 1024
val_windows: 512                 # validation scores this many held-out windows, evenly spaced (null: all)
val_samples: 16                  # validation point estimate = mean of this many draws (probabilistic models)
val_backend: auto                # fast-sampler backend of the validation draws (diffusion models only)
optimizer:
  _target_: torch.optim.Adam
  _partial_: true
  lr: 3.0e-4
scheduler: null
