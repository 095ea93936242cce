# python evaluate.py ckpt_path=outputs/.../predictor eval=open_loop
# python evaluate.py ckpt_path=outputs/.../predictor eval=closed_loop
# python evaluate.py model=none eval=closed_loop           (controller alone: the paper's ASMC row)
defaults:
  - _self_
  - paths: default
  - sim: default
  - vehicle: arm     # the platform (conf/vehicle): chi's joints, Mbar, nominal actuation
  - data: sim
  - window: default
  - eval: open_loop
  - predictor: default
  - accel: auto      # the speed wing: auto | off (the models' own code; aermani.accel.switch)
  - controller: asmc
  - mission: pick_place
  - logger: csv
  - hydra: default
  - model: null      # model=none: the controller alone; otherwise the model comes from ckpt_path

task_name: eval
run_name: ${eval.name}
seed: 0
ckpt_path: null
