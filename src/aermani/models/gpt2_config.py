"""GPT2Residual's settings (models/gpt2.py): the schema of conf/model/gpt2.yaml's ``config`` and the only home of its
defaults (plain Python: the config schemas read it before torch is imported)."""

from __future__ import annotations

from dataclasses import dataclass

from aermani.accel.layers import TRAIN_PATHS

ATTENTION = ("eager", "sdpa")
ENGINES = ("lean", "transformers")


@dataclass
class GPT2ResidualConfig:
    n_layer: int = 2
    n_embd: int = 64  # a multiple of n_head
    n_head: int = 4
    dropout: float = 0.0
    attn_implementation: str = "sdpa"  # one of ATTENTION
    engine: str = "lean"  # lean: the blocks as plain torch ops; transformers: GPT2Model.forward (same weights)
    # the layers the training loss runs through (accel.layers.TRAIN_PATHS; fused: GPT-2's GELU as one C++ pass
    # writing its derivative, where a C++ compiler builds it), all the same function; predictions run torch's
    train_path: str = "fused"
    # history frames per token: the L+1 frames, right-aligned, in groups of this many (the first zero-padded in front
    # when it does not divide L+1), each group one token; 1 is a token per frame
    frames_per_token: int = 1

    def __post_init__(self):
        if int(self.n_layer) < 1 or int(self.n_head) < 1 or int(self.n_embd) % int(self.n_head) != 0:
            raise ValueError(f"need n_layer>=1, n_head>=1 and n_embd divisible by n_head; got "
                             f"n_layer={self.n_layer}, n_embd={self.n_embd}, n_head={self.n_head}")
        if not 0.0 <= float(self.dropout) < 1.0:
            raise ValueError(f"dropout must be in [0, 1), got {self.dropout}")
        if self.attn_implementation not in ATTENTION:
            raise ValueError(f"attn_implementation={self.attn_implementation!r} not allowed; choose one of "
                             f"{ATTENTION}")
        if self.engine not in ENGINES:
            raise ValueError(f"engine={self.engine!r} not allowed; choose one of {ENGINES}")
        if self.train_path not in TRAIN_PATHS:
            raise ValueError(f"train_path must be one of {TRAIN_PATHS}, got {self.train_path!r}")
        if int(self.frames_per_token) < 1:
            raise ValueError(f"frames_per_token must be >= 1, got {self.frames_per_token}")
        self.n_layer, self.n_embd, self.n_head = int(self.n_layer), int(self.n_embd), int(self.n_head)
        self.frames_per_token = int(self.frames_per_token)
        self.dropout = float(self.dropout)
