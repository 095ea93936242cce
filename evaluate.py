"""Evaluate a checkpoint: ``python evaluate.py ckpt_path=<run>/predictor|<.ckpt> eval=open_loop|closed_loop``;
``python evaluate.py model=none eval=closed_loop`` flies the controller alone (the paper's ASMC row)."""

from aermani.apps import eval_main as main

if __name__ == "__main__":
    main()
