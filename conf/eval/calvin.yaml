# CALVIN's long-horizon evaluation (ABC->D: the D validation scene) through calvin_env: 1000 chains of 5
# subtasks, 360 steps each, judged by CALVIN's task oracle. Needs calvin_env (see experiments/calvin_table).
defaults:                       # composed in order
  - schema/calvin_chains@_here_ # its keys' types and ranges (vista_exp/schema.py), under this file's values
  - _self_                      # then this file
protocol: chains                # chains of subtasks (vista_exp/eval/chain_eval.py)
env: vista_exp.envs.calvin_adapter.CalvinChainEnv # the chain adapter: calvin_env behind the chain protocol (envs/calvin_adapter.py)
dataset_path: ???               # the extracted CALVIN dataset (e.g. ~/datasets/task_ABC_D): its validation/ scene
chains: 1000                    # chains played (CALVIN: 1000)
chains_drawn: 1000              # the fixed set drawn; eval.chains plays its first N (CALVIN: a prefix of its 1000)
chain_length: 5                 # subtasks per chain (CALVIN: 5)
chains_seed: 0                  # 0 = CALVIN's own draw of its evaluation chains
chains_file: null               # a chains file (write_chains layout) to play instead of a draw
steps_per_subtask: 360          # CALVIN's EP_LEN
execute_horizon: 4              # actions executed per predicted chunk (8 = "8-8", 4 = "8-4")
render_size: null               # rendered image side; null = the training store's (CALVIN's static camera: 200)
device: auto                    # where the policy runs: auto = cuda when available, else cpu
compile: auto                   # the discrete policy's decode step compiled (models/decoding.py): auto = on the CPU with a C compiler when queries come one at a time (num_envs <= 1, chains), at least 1000 chunks are decoded and the policy holds at most 1 GiB of weights; true; false = the reference loop
