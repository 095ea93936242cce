# python train.py                      -> regime_diffusion on the simulated default data, reduced CPU budget
# python train.py -m model=regime_diffusion,diffusion,mlp,gp,gpt2,sysid
defaults:
  - _self_
  - paths: default
  - sim: default
  - vehicle: arm     # the platform (conf/vehicle): chi's joints, Mbar, nominal actuation
  - data: sim
  - window: default
  - model: regime_diffusion
  - accel: auto      # the speed wing: auto | off (the models' own code; aermani.accel.switch)
  - trainer: cpu
  - logger: default
  - callbacks: default
  - hydra: default
  - experiment: null
  - hparams_search: null
  - debug: null

task_name: train
run_name: ${model.name}
seed: 0
threads: null        # torch CPU threads (null: torch's default); 1 helps GP/GPT-2 on a busy CPU
# Resume from <run dir>/checkpoints/last.ckpt when it exists (rerun the same command, same hydra.run.dir).
resume: true
ckpt_path: null
optimized_metric: val/rmse_norm
