# LIBERO, OpenVLA's protocol: the suite's fixed initial states in order, 10 wait steps, the suite's step limit.
defaults:                       # composed in order
  - schema/episodes@_here_      # its keys' types and ranges (vista_exp/schema.py), under this file's values
  - _self_                      # then this file
suite: null                     # null = the suite the policy was trained on
env: vista_exp.envs.libero_env.LiberoEnv # the simulator adapter (a SimEnv subclass) that plays the suite
tasks: null                     # list of tasks; null = every task of the suite
episodes_per_task: 50           # episodes per task (initial states 0..49)
execute_horizon: 4              # actions executed per predicted chunk (8 = "8-8", 4 = "8-4")
max_steps: null                 # the policy's steps after the wait; null = the suite's limit (spatial 220, object 280, goal 300, libero_10 520, libero_90 400)
seed_base: 0                    # index of the first initial state
init_states: true               # reset from the suite's fixed initial states
wait_steps: 10                  # OpenVLA waits 10 steps for objects to settle (not counted in max_steps)
env_seed: 0                     # OpenVLA seeds each task's simulator once, with 0, before its first reset
wait_action: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0]   # the action held during wait_steps (gripper open)
gripper: null                   # null = the training data's convention; env = as stored; openvla = OpenVLA's LIBERO post-processing
image_pipeline: auto             # how a frame becomes the policy's input: auto = openvla_rlds for a released OpenVLA snapshot, else policy; openvla_rlds = a JPEG round trip and TensorFlow's lanczos3 resize (and crop), as OpenVLA's RLDS training frames were made; policy = the frame as the policy's training store held it
render_size: null               # rendered image side; null = the training store's (a different value is an error)
num_envs: 8                     # simulators side by side: > 1 in subprocesses (gymnasium AsyncVectorEnv), 1 (or 0) in this process (SyncVectorEnv); one batched policy
batch_size: null                # most environments served by one policy call; null = num_envs
shard: null                     # i/n: only shard i of n of the episodes (launcher jobs split one evaluation; vista-report merges them)
device: auto                    # where the policy runs: auto = cuda when available, else cpu
compile: auto                   # the discrete policy's decode step compiled (models/decoding.py): auto = on the CPU with a C compiler when queries come one at a time (num_envs <= 1, chains), at least 1000 chunks are decoded and the policy holds at most 1 GiB of weights; true; false = the reference loop
video: true                     # write one rollout video per task
video_failures: false           # also write every failed episode to videos/failures/ (renders every frame of every episode)
blind_baseline: false           # also evaluate with the image replaced by a fixed blank frame
unnorm_key: null                # a released OpenVLA snapshot as policy: its statistics key; null = <suite> or <suite>_no_noops
record_vc: false                # also record visual conditioning at every policy query (success vs failure, Figure 3)
