# SLURM through hydra-submitit-launcher (the `cluster` extra): one SLURM job per sweep point, e.g.
#   vista-run -m hydra/launcher=slurm hydra.launcher.partition=gpu trainer=ddp trainer.devices=8 \
#     hydra.launcher.tasks_per_node=8 hydra.launcher.gpus_per_node=8 experiment=vista stage2.gamma=0.01,0.1,1
# Under trainer=ddp/fsdp SLURM starts one task per GPU (tasks_per_node = trainer.devices, nodes = trainer.num_nodes)
# and Lightning reads the ranks from SLURM; vista-run's rank 0 decides and writes (vista_exp/distributed.py).
defaults:                       # the plugin's SLURM settings, then the ones below
  - submitit_slurm
partition: null                 # sbatch --partition (null = the cluster's default)
account: null                   # sbatch --account (null = your default account)
nodes: 1                        # nodes per job (= trainer.num_nodes)
tasks_per_node: 1               # processes per node: 1, or one per GPU under trainer=ddp / trainer=fsdp (= trainer.devices)
gpus_per_node: 1                # GPUs per node
cpus_per_task: 8                # CPU cores per task (DataLoader workers: data.num_workers)
mem_gb: 120                     # host memory per node in GB
timeout_min: 1440               # wall-clock limit per job in minutes
max_num_timeout: 3              # requeue: how many times a preempted or timed-out job is resubmitted
signal_delay_s: 120             # SLURM signals the job this many seconds before its time limit
additional_parameters: {}       # any other sbatch option, e.g. {qos: high, constraint: a100}
