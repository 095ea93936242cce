root_dir: ${oc.env:AERMANI_ROOT,.}
output_dir: ${hydra:runtime.output_dir}
data_dir: ${paths.root_dir}/outputs/datasets
