# One Slurm array job per sweep (hydra-submitit-launcher). Set the site's partition (and account)
# on the command line, e.g. hydra.launcher.partition=cpu hydra.launcher.account=myproject.
# A full graded curriculum takes about 10 min on 2 cores; 60 min leaves room on slower nodes.
# Each job runs cpus_per_task torch threads (valve_torchrl.train).
_target_: hydra_plugins.hydra_submitit_launcher.submitit_launcher.SlurmLauncher
submitit_folder: ${hydra.sweep.dir}/.submitit/%j
timeout_min: 60
cpus_per_task: 2
gpus_per_node: null
tasks_per_node: 1
mem_gb: 8
nodes: 1
name: ${hydra.job.name}
stderr_to_stdout: false
partition: null
qos: null
comment: null
constraint: null
exclude: null
gres: null
cpus_per_gpu: null
gpus_per_task: null
mem_per_gpu: null
mem_per_cpu: null
account: null
signal_delay_s: 120
max_num_timeout: 0
additional_parameters: {}
array_parallelism: 256
setup: null
