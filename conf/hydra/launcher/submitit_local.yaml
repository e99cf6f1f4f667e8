# Jobs as submitit processes on this machine (hydra-submitit-launcher): the Slurm code path
# without a cluster, for trying a cluster setup locally. submitit starts every job at once, so
# keep the sweep small or use joblib. Logs: ${hydra.sweep.dir}/.submitit/<job id>/.
_target_: hydra_plugins.hydra_submitit_launcher.submitit_launcher.LocalLauncher
submitit_folder: ${hydra.sweep.dir}/.submitit/%j
timeout_min: 120
cpus_per_task: 1
gpus_per_node: null
tasks_per_node: 1
mem_gb: 4
nodes: 1
name: ${hydra.job.name}
stderr_to_stdout: false
