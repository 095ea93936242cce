"""Evaluate a checkpoint: ``python evaluate.py ckpt_path=<predictor.pt|.ckpt> eval=open_loop|closed_loop``;
``python evaluate.py model=none eval=closed_loop`` flies the controller alone (the paper's ASMC row)."""

import os

import hydra
from omegaconf import DictConfig

os.environ.setdefault("WANDB_MODE", "offline")


@hydra.main(version_base="1.3", config_path="conf", config_name="eval")
def main(cfg: DictConfig):
    from aermani.eval.cli import evaluate

    evaluate(cfg)


if __name__ == "__main__":
    main()
