"""GPT-2 baseline (Decision-Transformer style, Chen et al. 2021): a causal transformer over the
history window, autoregressive over the horizon.

Tokens: each of the L+1 frames is linearly embedded to one token (GPT-2 adds its learned
positional embedding); with frames_per_token P > 1, each group of P consecutive frames (right-aligned, the first
group zero-padded in front) is one token, so the model sees the same window in fewer tokens. The output at the last
history token predicts H_t.
Horizon tokens: future states are unknown when H_t is predicted, so the token for horizon step
k >= 1 is  frame_embed(last frames) + h_embed(H_{t+k-1}) : the current frame's features with the
previous residual fed back; its output predicts H_{t+k}. Training uses teacher forcing (true H),
inference feeds back its own predictions.

The GPT2Model is always built from a GPT2Config: no pretrained weights, nothing downloaded.

Two engines compute the same function from the same GPT2Model weights (``engine``, an execution key):
"transformers" calls GPT2Model.forward; "lean" runs the blocks as a few torch ops each (layer norms, the Conv1D
weights as addmm, scaled dot-product attention), without the library's mask building and cache plumbing, and in
the last block computes queries (their third of the input projection), the MLP and the output only at the tokens
whose outputs are used: training reads the outputs from the last frame token on (S of the L+S tokens), the
controller only the last frame token's
(predict_first: one pass over the history tokens, no horizon tokens). The training loss of the lean engine runs
its MLP activation through accel's layer set (train_path; fused: GPT-2's GELU as one C++ pass that also writes the
derivative), the same function as the module's.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn
from transformers import GPT2Config, GPT2Model

from aermani.accel.layers import training_layers
from aermani.models.base import ResidualModel, WindowSpec
from aermani.models.gpt2_config import GPT2ResidualConfig
from aermani.models.layers import ReferenceLayers

class GPT2Residual(ResidualModel):
    name = "gpt2"
    use_ema = True
    execution_keys = ("engine", "train_path")
    export_options = {"engine": "lean"}  # transformers' mask building uses aten::diff, which ONNX lacks

    def __init__(self, spec: WindowSpec, config: GPT2ResidualConfig | None = None):
        config = config or GPT2ResidualConfig()
        super().__init__(spec, config)
        n_layer, n_embd, n_head = config.n_layer, config.n_embd, config.n_head
        dropout, attn_implementation = config.dropout, config.attn_implementation
        per = config.frames_per_token
        if per > spec.history + 1:
            raise ValueError(f"frames_per_token={per} exceeds the window's L+1={spec.history + 1} frames")
        self.history_tokens = -(-(spec.history + 1) // per)
        cfg = GPT2Config(
            vocab_size=1, bos_token_id=0, eos_token_id=0,  # tokens come in as embeddings; wte is unused
            n_positions=self.history_tokens + spec.horizon - 1, n_embd=int(n_embd), n_layer=int(n_layer),
            n_head=int(n_head), n_inner=4 * int(n_embd),
            resid_pdrop=float(dropout), embd_pdrop=float(dropout), attn_pdrop=float(dropout),
            use_cache=False, attn_implementation=attn_implementation,
            # GPT-2's tanh-approximate GELU as torch's one fused kernel; "gelu_new" spells the same formula in
            # about ten elementwise passes. Same loss, gradients to float32 rounding (speed: docs/decisions.md).
            activation_function="gelu_pytorch_tanh",
        )
        self.transformer = GPT2Model(cfg)
        self.frame_embed = nn.Linear(per * spec.frame_dim, int(n_embd))
        self.h_embed = nn.Linear(spec.h_dim, int(n_embd))
        self.head = nn.Linear(int(n_embd), spec.h_dim)

    def tokens(self, frames: torch.Tensor, H_prev: torch.Tensor | None) -> torch.Tensor:
        """(B, N [+K], n_embd): the N history tokens (one per frames_per_token frames), then one token per fed-back
        residual H_prev (B, K, 8)."""
        per = self.config["frames_per_token"]
        if per > 1:
            B, T, D = frames.shape
            frames = F.pad(frames, (0, 0, self.history_tokens * per - T, 0)).reshape(B, self.history_tokens, per * D)
        tok = self.frame_embed(frames)
        if H_prev is None or H_prev.shape[1] == 0:
            return tok
        extra = tok[:, -1:] + self.h_embed(H_prev)
        return torch.cat([tok, extra], dim=1)

    def hidden(self, frames: torch.Tensor, H_prev: torch.Tensor | None = None, outputs_from: int = 0,
               layers=ReferenceLayers) -> torch.Tensor:
        """Last hidden states (B, T - outputs_from, n_embd) of the tokens from index outputs_from on; layers: the
        layer set whose mlp_act the lean blocks run (default: the modules' own)."""
        tok = self.tokens(frames, H_prev)
        if self.config["engine"] == "transformers":
            return self.transformer(inputs_embeds=tok).last_hidden_state[:, outputs_from:]
        return self._lean_hidden(tok, outputs_from, layers)

    def _lean_hidden(self, tok: torch.Tensor, outputs_from: int, layers) -> torch.Tensor:
        gpt = self.transformer
        x = gpt.drop(tok + gpt.wpe.weight[: tok.shape[1]])
        last = len(gpt.h) - 1
        for i, block in enumerate(gpt.h):
            x = self._lean_block(block, x, outputs_from if i == last else 0, layers)
        return gpt.ln_f(x)

    def _lean_block(self, block, x: torch.Tensor, q_from: int, layers) -> torch.Tensor:
        """GPT2Block.forward (pre-norm attention and MLP, residuals), queries and outputs from token q_from on."""
        B, T, E = x.shape
        attn, mlp = block.attn, block.mlp
        heads = attn.num_heads
        h = block.ln_1(x)
        w, b = attn.c_attn.weight, attn.c_attn.bias  # Conv1D: (E, 3E), columns q | k | v
        Tq = T - q_from
        if q_from == 0:
            qkv = torch.addmm(b, h.reshape(B * T, E), w).view(B, T, 3, heads, E // heads)
            q, k, v = qkv.permute(2, 0, 3, 1, 4)  # (B, heads, T, head_dim) each
        else:  # keys and values at every token, queries only where outputs are read
            kv = torch.addmm(b[E:], h.reshape(B * T, E), w[:, E:]).view(B, T, 2, heads, E // heads)
            k, v = kv.permute(2, 0, 3, 1, 4)
            q = torch.addmm(b[:E], h[:, q_from:].reshape(B * Tq, E), w[:, :E]).view(B, Tq, heads, E // heads)
            q = q.transpose(1, 2)
        x = x[:, q_from:]
        p_drop = attn.attn_dropout.p if self.training else 0.0
        if self.config["attn_implementation"] == "sdpa":
            # query j sits at position q_from + j and sees keys 0..q_from + j (is_causal aligns top-left)
            mask = None if q_from == 0 else torch.ones(Tq, T, dtype=torch.bool, device=x.device).tril(q_from)
            y = F.scaled_dot_product_attention(q, k, v, attn_mask=mask, dropout_p=p_drop, is_causal=mask is None,
                                               scale=attn.scaling)
        else:
            scores = (q @ k.transpose(-1, -2)) * attn.scaling
            future = torch.ones(Tq, T, dtype=torch.bool, device=x.device).triu(q_from + 1)
            y = F.dropout(scores.masked_fill(future, float("-inf")).softmax(-1), p_drop, self.training) @ v
        y = torch.addmm(attn.c_proj.bias, y.transpose(1, 2).reshape(B * Tq, E), attn.c_proj.weight)
        x = x + attn.resid_dropout(y.view(B, Tq, E))
        h = layers.mlp_act(mlp, torch.addmm(mlp.c_fc.bias, block.ln_2(x).reshape(B * Tq, E), mlp.c_fc.weight))
        return x + mlp.dropout(torch.addmm(mlp.c_proj.bias, h, mlp.c_proj.weight).view(B, Tq, E))

    def _teacher_forced(self, frames: torch.Tensor, H: torch.Tensor, layers=ReferenceLayers) -> torch.Tensor:
        """All S predictions in one causal pass: output at token N-1+k (N history tokens) predicts H_{t+k}."""
        return self.head(self.hidden(frames, H[:, :-1], outputs_from=self.history_tokens - 1, layers=layers))

    def loss(self, frames: torch.Tensor, H: torch.Tensor, path: str | None = None) -> dict[str, torch.Tensor]:
        """Teacher-forced MSE over the horizon; path: the train_path whose layers run it (default: the config's)."""
        layers = training_layers(path or self.config["train_path"], H.device)
        mse = torch.mean((self._teacher_forced(frames, H, layers) - H) ** 2)
        return {"loss": mse, "mse": mse.detach()}

    def predict(self, frames: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
        last = self.history_tokens - 1
        preds: list[torch.Tensor] = []
        for k in range(self.spec.horizon):  # S <= ~10 tokens: recomputing is cheaper than a KV cache's bookkeeping
            H_prev = torch.stack(preds, 1) if preds else None
            preds.append(self.head(self.hidden(frames, H_prev, outputs_from=last + k)[:, -1]))
        return torch.stack(preds, 1)

    def predict_first(self, frames: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
        return self.head(self.hidden(frames, outputs_from=self.history_tokens - 1)[:, -1])
