"""ONNX Runtime backend of the fast diffusion sampler (``backend="onnx"``).

The dense-lowered core (accel.sampler.dense_core.DenseCore) is traced once per (batch, final_step) into one ONNX
graph with the K-step loop unrolled, so a control step is one ``InferenceSession.run`` call: no Python and no
PyTorch dispatcher between the ~600 small kernels. The tracer writes a weight as a new constant at every use
(55 MB for the default model); the constants are turned into initializers and identical ones merged, so the graph
holds each matrix once, about the size of the dense weights.
"""

from __future__ import annotations

import io
import warnings

import numpy as np
import torch
from torch import nn

from aermani.accel.sampler.backends.base import Backend


def _share_constants(model) -> None:
    """Turn Constant nodes into initializers and give every repeated tensor one copy (in place)."""
    canonical, alias, tensors = {}, {}, list(model.graph.initializer)
    nodes = []
    for node in model.graph.node:
        if node.op_type == "Constant" and len(node.attribute) == 1 and node.attribute[0].name == "value":
            t = node.attribute[0].t
            t.name = node.output[0]
            tensors.append(t)
        else:
            nodes.append(node)
    keep = []
    for t in tensors:
        key = (t.data_type, tuple(t.dims), t.raw_data, tuple(t.float_data), tuple(t.int64_data))
        if key in canonical:
            alias[t.name] = canonical[key]
        else:
            canonical[key] = t.name
            keep.append(t)
    del model.graph.initializer[:]
    model.graph.initializer.extend(keep)
    del model.graph.node[:]
    model.graph.node.extend(nodes)
    for node in model.graph.node:
        for i, name in enumerate(node.input):
            if name in alias:
                node.input[i] = alias[name]


class FixedStep(nn.Module):
    """module(frames, noise, final_step) with final_step baked in (ONNX graphs take tensors only)."""

    def __init__(self, module, final_step: int):
        super().__init__()
        self.module, self.final_step = module, final_step

    def forward(self, frames, noise):
        return self.module(frames, noise, self.final_step)


def to_onnx_bytes(module, inputs: dict, batch_axes: dict | None = None, metadata: dict | None = None) -> bytes:
    """Trace module(*inputs.values()) (the tensors named by the keys) into one ONNX graph with the output "h" (loops
    unrolled, constants shared). batch_axes: {input name: its batch axis} for a batch free at run time (h's is 0);
    None fixes the traced sizes."""
    import onnx

    axes = {**{k: {a: "batch"} for k, a in batch_axes.items()}, "h": {0: "batch"}} if batch_axes else None
    buf = io.BytesIO()
    with warnings.catch_warnings(), torch.no_grad():
        warnings.simplefilter("ignore")  # the TorchScript-based exporter is deprecated but needs no onnxscript
        torch.onnx.export(module, tuple(inputs.values()), buf, dynamo=False, opset_version=18,
                          input_names=list(inputs), output_names=["h"], dynamic_axes=axes, do_constant_folding=True)
    model = onnx.load_from_string(buf.getvalue())
    _share_constants(model)
    for k, v in (metadata or {}).items():
        model.metadata_props.add(key=str(k), value=str(v))
    return model.SerializeToString()


def export_core_onnx(core, batch: int, final_step: int) -> bytes:
    """Serialized ONNX model of one reverse process: inputs frames (B, L+1, F), noise (n_noise, B, S, h_dim)."""
    frames = torch.zeros(batch, core.L1, core.frame_dim)
    noise = torch.zeros(core.n_noise, batch, core.S, core.h_dim)
    return to_onnx_bytes(FixedStep(core, final_step), {"frames": frames, "noise": noise})


class OnnxCore:
    """Callable like DenseCore: (frames, noise, final_step) -> H (torch tensors), run by ONNX Runtime."""

    def __init__(self, core, batch: int, threads: int | None = None):
        try:
            import onnxruntime  # noqa: F401
        except ImportError as e:
            raise ImportError("backend='onnx' needs onnxruntime: pip install 'aermani[export]'") from e
        self.core, self.batch = core, int(batch)
        # 1 thread by default: it leaves the other core to the controller and simulator, and a second one pays a
        # barrier per kernel; it helps only where the weights exceed one core's L2 (bench_inference: onnx, onnx2).
        self.threads = 1 if threads is None else int(threads)
        self._sessions: dict[int, object] = {}
        self._bytes: dict[int, bytes] = {}

    def session_bytes(self, final_step: int) -> bytes:
        """The serialized ONNX graph behind the session for final_step."""
        self.session(final_step)
        return self._bytes[final_step]

    def session(self, final_step: int):
        if final_step not in self._sessions:
            import onnxruntime as ort

            so = ort.SessionOptions()
            so.intra_op_num_threads, so.inter_op_num_threads = self.threads, 1
            so.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
            so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
            onnx_bytes = self._bytes[final_step] = export_core_onnx(self.core, self.batch, final_step)
            self._sessions[final_step] = ort.InferenceSession(onnx_bytes, so, providers=["CPUExecutionProvider"])
        return self._sessions[final_step]

    def __call__(self, frames: torch.Tensor, noise: torch.Tensor, final_step: int = 0) -> torch.Tensor:
        feeds = {"frames": np.ascontiguousarray(frames.detach().numpy(), dtype=np.float32),
                 "noise": np.ascontiguousarray(noise.detach().numpy(), dtype=np.float32)}
        return torch.from_numpy(self.session(int(final_step)).run(None, feeds)[0])


class OnnxBackend(Backend):
    lowerings = ("dense",)

    @classmethod
    def unavailable(cls) -> str | None:
        try:
            import onnx  # noqa: F401
            import onnxruntime  # noqa: F401
        except ImportError as e:
            return f"needs onnx and onnxruntime (pip install 'aermani[export]'): {e}"
        return None

    @classmethod
    def build(cls, core, batch: int, final_step: int, threads: int | None):
        run = OnnxCore(core, batch, threads=threads)
        run.session(final_step)  # built now: the first control step must not pay for the export
        return run
