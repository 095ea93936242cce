"""The diffusion models' training layers in faster forms (model.config.train_path): fast.py and fused.py."""
