# Where things live. EV2HANDS_ROOT moves them all (default: the current directory).
root_dir: ${oc.env:EV2HANDS_ROOT,.}
data_dir: ${paths.root_dir}/data
log_dir: ${paths.root_dir}/logs
output_dir: ${hydra:runtime.output_dir}
