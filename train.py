"""Train a residual model: ``python train.py [model=...] [experiment=...] [-m ...]``."""

import os

import hydra
from omegaconf import DictConfig

os.environ.setdefault("WANDB_MODE", "offline")  # no account or network needed; `wandb sync` uploads later


@hydra.main(version_base="1.3", config_path="conf", config_name="train")
def main(cfg: DictConfig):
    from aermani.training.run import train

    return train(cfg)


if __name__ == "__main__":
    main()
