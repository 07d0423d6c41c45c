# Local jobs through submitit, one GPU each: a sweep on one multi-GPU machine runs its points side by side, e.g.
#   vista-run -m hydra/launcher=local_gpu experiment=vista stage2.gamma=0.01,0.1,1
defaults:                       # the plugin's local settings, then the ones below
  - submitit_local
gpus_per_node: 1                # GPUs per job (submitit sets CUDA_VISIBLE_DEVICES)
tasks_per_node: 1               # one process per job
cpus_per_task: 8                # CPU cores per job
timeout_min: 1440               # wall-clock limit per job in minutes
