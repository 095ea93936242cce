"""How close the test suite's float32 comparisons come to their bounds: for each implementation the tests compare
with a float64 reference (tests/reference64.py), the ratio max |impl - ref64| / bound over many random inputs
(<= 1 passes; the tests use a few of these inputs each). Run it once per instruction set the native kernels are
built for (it lives beside the suite because it imports the suite's helpers, top-level modules of tests/):

    OMP_NUM_THREADS=1 python tests/tolerance_margins.py [--seeds 20]
    AERMANI_NATIVE_MARCH=x86-64-v2 OMP_NUM_THREADS=1 python tests/tolerance_margins.py

Prints one line per (computation, implementation): inputs, the worst and the median ratio.
"""

from __future__ import annotations

import argparse
import platform
import statistics
import time

import torch

from reference64 import error_ratio, float32_bound, last_step, reverse_process


def _cpu() -> str:
    try:
        return next(ln.split(":", 1)[1].strip() for ln in open("/proc/cpuinfo") if ln.startswith("model name"))
    except (OSError, StopIteration):
        return platform.processor() or platform.machine()


def sampler_ratios(seeds: int) -> dict:
    """The reverse process of each fast path (tests/test_diffusion.py's trained model, batch 5, H^0 and H^1)."""
    from aermani.accel.sampler.fast import FastDiffusionSampler
    from test_diffusion import _noise_like_reference, regime_batch, train

    model = train("regime_diffusion", 60)
    paths = {"eager-dense": dict(lowering="dense"), "eager-taps": dict(lowering="taps"),
             "native": dict(backend="native"), "torchscript": dict(backend="torchscript"),
             "onnx": dict(backend="onnx")}
    out = {}
    for name, kw in paths.items():
        fs = FastDiffusionSampler(model, batch=5, final_step=1, **kw)
        for seed in range(seeds):
            f, _ = regime_batch(5, torch.Generator().manual_seed(1000 + seed))
            for step in (0, 1):
                ref64 = reverse_process(model, f, 1, seed, final_step=step)
                bound = float32_bound(ref64, reverse_process(model, f, 1, seed, torch.float32, step), 20 - step)
                got = fs(f, noise=_noise_like_reference(fs, seed), final_step=step)
                out.setdefault((f"sampler H^{step} (K=20, 5 windows)", name), []).append(
                    error_ratio(got.reshape(ref64.shape), ref64, bound))
    return out


def validation_draw_ratios(seeds: int) -> dict:
    """The validation draws (tests/test_training_fast.py): 32 windows x 3 draws per input batch."""
    from aermani.training.module import ResidualLitModule
    from test_training_fast import SMALL, SPEC

    out = {}
    for seed in range(seeds):
        torch.manual_seed(seed)
        module = ResidualLitModule("regime_diffusion", SMALL, SPEC.as_dict(), val_samples=3, val_backend="auto")
        module.on_validation_epoch_start()
        frames = torch.randn(32, 11, 24, generator=torch.Generator().manual_seed(100 + seed))
        got = module.draws(frames, torch.Generator().manual_seed(seed))
        want = module.ema.sample(frames, 3, torch.Generator().manual_seed(seed))
        ref64 = reverse_process(module.ema, frames, 3, seed)
        bound = float32_bound(ref64, want, 20)
        out.setdefault(("validation draws (K=20, 96 chains)", module._sampler.backend), []).append(
            error_ratio(got, ref64, bound))
    return out


def batch_draw_ratios(seeds: int) -> dict:
    """FastDraws H^0/H^1 and the last step (tests/test_batch_draws.py): 16 windows x 3 draws per input batch."""
    from aermani.accel.sampler.draws import FastDraws
    from test_batch_draws import MODELS, _model, _windows

    out = {}
    for kind in sorted(MODELS):
        model = _model(kind)
        K = len(model.scheduler.timesteps)
        for backend in ("auto", "eager"):
            fast = FastDraws(model, backend)
            for seed in range(seeds):
                f = _windows(16, 100 + seed)
                with torch.inference_mode():
                    got = fast(f, 3, torch.Generator().manual_seed(seed), (0, 1))
                for k in (0, 1):
                    ref64 = reverse_process(model, f, 3, seed, final_step=k)
                    bound = float32_bound(ref64, reverse_process(model, f, 3, seed, torch.float32, k), K - k)
                    out.setdefault((f"batch draws H^{k} {kind} (K={K})", fast.backend), []).append(
                        error_ratio(got[k], ref64, bound))
                if backend == "auto":
                    ref64 = last_step(model, f, got[1])
                    bound = float32_bound(ref64, last_step(model, f, got[1], torch.float32), 1)
                    out.setdefault((f"last step {kind}", fast.backend), []).append(error_ratio(got[0], ref64, bound))
    return out


def gradient_ratios(seeds: int) -> dict:
    """Loss gradients of the fast and fused training paths (tests/test_training_fast.py, _fused.py)."""
    from aermani.models.base import build_model
    from test_training_fast import GRAD_STEPS, MODEL_CASES, SMALL, SPEC, _grads, grads64

    out = {}
    for i, (name, kw) in enumerate(MODEL_CASES):
        for seed in range(seeds):
            torch.manual_seed(seed)
            model = build_model(name, SPEC, **{**SMALL, **kw}).train()
            frames, H = 2 * torch.randn(64, 11, 24), 2 * torch.randn(64, 8, 8)
            _, g_ref = _grads(model, frames, H, "reference")
            _, g64 = grads64(model, frames, H)
            for path in ("fast", "fused"):
                _, g = _grads(model, frames, H, path)
                worst = max(error_ratio(a, r, float32_bound(r, b, GRAD_STEPS, scale=float(r.abs().max())))
                            for a, b, r in zip(g, g_ref, g64))
                out.setdefault((f"loss gradients, model case {i}", path), []).append(worst)
    return out


def fused_layer_ratios(seeds: int) -> dict:
    """One fused layer's output and gradients (tests/test_training_fused.py's CASES)."""
    from aermani.accel.layers import fused as fused_ops
    from test_training_fused import CASES, _layer_case, _layer_reference64, _reference_layer

    out = {}
    for c_in, c_out, k, dilation, groups, pad, film, res, act in CASES:
        for seed in range(seeds):
            torch.manual_seed(seed)
            conv, norm, x, f, r = _layer_case(c_in, c_out, k, dilation, groups, pad, film, res, torch.float32)
            want = _reference_layer(x, conv, norm, act, pad, f, r)
            got = fused_ops.conv_gn_act(x, conv, norm, act, pad=pad, film=f, res=r)
            g = torch.randn_like(want)
            inputs = [x, conv.weight, conv.bias, norm.weight, norm.bias] + [t for t in (f, r) if t is not None]
            y64, grads64, steps = _layer_reference64(conv, norm, act, pad, x, f, r, g)
            worst = max(error_ratio(a, r64, float32_bound(r64, b, steps, scale=float(r64.abs().max())))
                        for a, b, r64 in zip([got, *torch.autograd.grad(got, inputs, g)],
                                             [want, *torch.autograd.grad(want, inputs, g)], [y64, *grads64]))
            out.setdefault(("fused layers (9 cases), output + gradients", "fused"), []).append(worst)
    return out


def adam_ratios(seeds: int) -> dict:
    """Five fused Adam steps against the multi-tensor ones (tests/test_training_fast.py)."""
    import copy

    from aermani.models.base import build_model
    from reference64 import float32_normals
    from test_training_fast import SMALL, SPEC

    out = {}
    for seed in range(seeds):
        torch.manual_seed(seed)
        models = [build_model("regime_diffusion", SPEC, **SMALL) for _ in range(2)]
        models[1].load_state_dict(models[0].state_dict())
        models.append(copy.deepcopy(models[1]).double())
        opts = [torch.optim.Adam(m.parameters(), lr=1e-2, **kind)
                for m, kind in zip(models, ({"fused": True}, {"foreach": True}, {"foreach": True}))]
        frames, H = torch.randn(32, 11, 24), torch.randn(32, 8, 8)
        for step in range(5):
            for m, opt in zip(models, opts):
                dtype = next(m.parameters()).dtype
                torch.manual_seed(step)
                opt.zero_grad()
                with float32_normals():
                    m.loss(frames.to(dtype), H.to(dtype), "reference")["loss"].backward()
                opt.step()
        worst = max(error_ratio(a, r, float32_bound(r.detach(), b, 5))
                    for a, b, r in zip(*(list(m.parameters()) for m in models)))
        out.setdefault(("5 Adam steps, weights", "fused"), []).append(worst)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=20, help="random input batches per computation")
    args = ap.parse_args()
    from aermani.accel import build as native_build

    torch.set_num_threads(1)
    start = time.perf_counter()
    print(f"# {_cpu()}; native kernels -march={native_build.march()}; {args.seeds} input batches each")
    print(f"{'computation':52s} {'implementation':14s} {'inputs':>6s} {'worst':>6s} {'median':>6s}")
    for measure in (validation_draw_ratios, batch_draw_ratios, sampler_ratios, gradient_ratios, fused_layer_ratios,
                    adam_ratios):
        for (what, impl), ratios in measure(args.seeds).items():
            print(f"{what:52s} {impl:14s} {len(ratios):6d} {max(ratios):6.3f} {statistics.median(ratios):6.3f}",
                  flush=True)
    print(f"# wall {time.perf_counter() - start:.0f} s")


if __name__ == "__main__":
    main()
