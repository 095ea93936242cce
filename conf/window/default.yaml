# The window every model sees (docs/design.md §4): L+1 frames of history, S steps of horizon; the schema and its one
# check are aermani.models.base.WindowSpec. Ablate with window.history=5,10,20 (L); window.horizon must divide by
# the U-Net's downsampling. Evaluation uses it only with model=none (a checkpoint carries its own window).
history: 10
horizon: 8
