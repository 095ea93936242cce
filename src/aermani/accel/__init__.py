"""The speed wing: faster forms of the diffusion models' training layers and reverse process, each the same function
as the models' reference code (tested against it), none needed for a result.

    build.py       the system C++ compiler's build of native/*.cpp into a per-user cache, loaded with ctypes
    layers/        the training layers: fast (convolutions as GEMMs) and fused (C++ kernels)
    sampler/       the reverse process: lowerings of the U-Net (dense, taps) run by a backend (eager, torchscript,
                   compile, onnx, native)
    native/        the C++ sources (training kernels, the reverse process as one loop)
"""
