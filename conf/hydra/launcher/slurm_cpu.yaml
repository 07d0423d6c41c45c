# SLURM CPU jobs for evaluation only: the simulators run on CPUs, so evaluation need not hold a GPU, e.g.
#   vista-run -m hydra/launcher=slurm_cpu pipeline.train=false experiment=vista eval.execute_horizon=4,8
# (pipeline.train=false: reuse the artifacts a GPU sweep trained; a missing one is an error, nothing trains here).
defaults:                       # the SLURM settings above, then the ones below
  - slurm
  - _self_
gpus_per_node: 0                # no GPU
tasks_per_node: 1               # one process per job
cpus_per_task: 4                # cores per job (eval.num_envs simulator processes share them)
mem_gb: 16                      # host memory in GB
timeout_min: 240                # wall-clock limit per job in minutes
