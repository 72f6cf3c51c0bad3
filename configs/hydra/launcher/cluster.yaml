# Dispatch a sweep's runs to SLURM through hydra-submitit-launcher (pip install -e ".[cluster]"), e.g.
#   python -m trainers.facmac -m hydra/launcher=cluster n_homes=10,30,100 seed=0,1,2 hydra.launcher.partition=cpu
# Every run writes its results.json into the sweep folder as with the local launcher.
defaults:
  - submitit_slurm

timeout_min: 120
cpus_per_task: 2
mem_gb: 16
nodes: 1
tasks_per_node: 1
