# @package _global_
# All six residual models at one budget: python train.py -m experiment=zoo
task_name: zoo
hydra:
  sweeper:
    params:
      model: regime_diffusion,diffusion,mlp,gp,gpt2,sysid
