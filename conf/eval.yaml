# python evaluate.py ckpt_path=outputs/.../predictor.pt eval=open_loop
# python evaluate.py ckpt_path=outputs/.../predictor.pt eval=closed_loop
# python evaluate.py model=none eval=closed_loop           (controller alone: the paper's ASMC row)
defaults:
  - _self_
  - paths: default
  - sim: default
  - vehicle: arm     # the platform (conf/vehicle): chi's joints, Mbar, nominal actuation
  - data: sim
  - window: default
  - eval: open_loop
  - controller: asmc
  - mission: pick_place
  - logger: csv
  - hydra: default
  - model: null      # model=none: the controller alone; otherwise the model comes from ckpt_path

task_name: eval
run_name: ${eval.name}
seed: 0
ckpt_path: null
# Online predictor options (docs/design.md §7). output_step: null = model default (diffusion: 1, the
# paper's H^1); n_samples: average of n samples; backend: auto (the fastest here: native where a C++ compiler
# builds it, else torchscript; one log line says which) | eager | torchscript | compile | onnx | native (diffusion);
# lowering: null (the backend's own) | dense | taps (taps with backend=compile compiles for minutes once).
# eval=open_loop draws diffusion samples through the same backend and lowering (runtime/batch.py); there
# backend=eager is the model's reference loop (model.sample), the same noise, the slow path.
predictor:
  output_step: null
  n_samples: 1
  backend: auto
  lowering: null
  inference: null        # diffusion: null (the checkpoint's sampler) | ddpm | ddim, the same weights
  inference_steps: null  # diffusion: null (the checkpoint's, K) | 1..K reverse steps, e.g. ddim with 5
