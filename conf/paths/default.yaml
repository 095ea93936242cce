# Run folders (conf/hydra/default.yaml) and relative data.root both start from here: $AERMANI_ROOT, else the
# working directory (aermani.data.config.resolve_root).
root_dir: ${oc.env:AERMANI_ROOT,.}
output_dir: ${hydra:runtime.output_dir}
