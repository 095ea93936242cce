# evaluate.py model=none: the controller alone, no learned residual (the paper's "ASMC" row). Not trainable.
name: none
