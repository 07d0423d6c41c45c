# Meta-World: fresh random resets from seeds held out from demonstration generation, 500 steps.
defaults:                       # composed in order
  - schema/episodes@_here_      # its keys' types and ranges (vista_exp/schema.py), under this file's values
  - _self_                      # then this file
suite: null                     # null = the suite the policy was trained on
env: vista_exp.envs.metaworld_env.MetaWorldEnv # the simulator adapter (a SimEnv subclass) that plays the suite
tasks: null                     # list of tasks; null = the policy's training tasks
episodes_per_task: 10           # episodes per task
execute_horizon: 4              # actions executed per predicted chunk (8 = "8-8", 4 = "8-4")
max_steps: 500                  # the policy's step budget per episode (after any wait steps)
seed_base: 1000000000           # first reset seed; demonstration seeds stay below 10^9, so these are held out
init_states: false              # true = the suite's fixed initial states (LIBERO)
wait_steps: 0                   # steps of wait_action before the policy acts
env_seed: null                  # null = every episode seeds its own random reset (seed_base + i)
wait_action: [0.0, 0.0, 0.0, -1.0]   # the action held during wait_steps (gripper open)
gripper: null                   # null = the training data's convention; env = as stored; openvla = OpenVLA's LIBERO post-processing
image_pipeline: auto             # how a frame becomes the policy's input: auto = openvla_rlds for a released OpenVLA snapshot, else policy; openvla_rlds = a JPEG round trip and TensorFlow's lanczos3 resize (and crop), as OpenVLA's RLDS training frames were made; policy = the frame as the policy's training store held it
render_size: null               # rendered image side; null = the training store's (a different value is an error)
num_envs: 16                    # simulators side by side: > 1 in subprocesses (gymnasium AsyncVectorEnv), 1 (or 0) in this process (SyncVectorEnv); one batched policy; 16 outrun 8 on 2 cores (benchmarks/eval_throughput.py)
batch_size: null                # most environments served by one policy call; null = num_envs
shard: null                     # i/n: only shard i of n of the episodes (launcher jobs split one evaluation; vista-report merges them)
device: auto                    # where the policy runs: auto = cuda when available, else cpu
compile: auto                   # the discrete policy's decode step compiled (models/decoding.py): auto = on the CPU with a C compiler when queries come one at a time (num_envs <= 1, chains), at least 1000 chunks are decoded and the policy holds at most 1 GiB of weights; true; false = the reference loop
video: true                     # write one rollout video per task
video_failures: false           # also write every failed episode to videos/failures/ (renders every frame of every episode)
blind_baseline: false           # also evaluate with the image replaced by a fixed blank frame
unnorm_key: null                # a released OpenVLA snapshot as policy: its statistics key; null = <suite> or <suite>_no_noops
record_vc: false                # also record visual conditioning at every policy query (success vs failure, Figure 3)
