# Autoregressive GPT-2 (HF GPT2Model from a GPT2Config, no downloaded weights) over per-step tokens
# (aermani.models.gpt2_config.GPT2ResidualConfig).
defaults:
  - _module
  - config: gpt2
  - _self_
name: gpt2
optimizer:
  lr: 3.0e-4
