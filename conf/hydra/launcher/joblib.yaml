# The local default for -m: jobs as processes on this machine (hydra-joblib-launcher).
# Two workers for two cores; a job in a multirun runs threads = cores // n_jobs torch threads
# (valve_torchrl.train), since OpenMP processes that share cores spin-wait against each other.
# Hydra validates this file against the plugin's schema of the same name.
_target_: hydra_plugins.hydra_joblib_launcher.joblib_launcher.JoblibLauncher
n_jobs: 2
backend: null
prefer: processes
require: null
verbose: 0
timeout: null
pre_dispatch: 2*n_jobs
batch_size: auto
temp_folder: null
max_nbytes: null
mmap_mode: r
