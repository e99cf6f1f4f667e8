# Jobs as Ray tasks (hydra-ray-launcher, the optional extra: pip install -e '.[ray]').
# address null starts a local Ray; ray.init.address=auto (or ray://head:10001) joins a cluster
# whose nodes have this package installed. Each task reserves num_cpus cores.
_target_: hydra_plugins.hydra_ray_launcher.ray_launcher.RayLauncher
ray:
  init:
    address: null
  remote:
    num_cpus: 1
