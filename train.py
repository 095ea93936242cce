"""Train a residual model: ``python train.py [model=...] [experiment=...] [-m ...]``."""

from aermani.apps import train_main as main

if __name__ == "__main__":
    main()
