# Long-horizon chains on a LIBERO-90 scene, CALVIN's protocol: subtasks one after another without a reset,
# each judged by its own BDDL goal; success at 1..chain_length in a row and the average length.
defaults:                       # composed in order
  - schema/libero_chains@_here_ # its keys' types and ranges (vista_exp/schema.py), under this file's values
  - _self_                      # then this file
protocol: chains                # chains of subtasks (vista_exp/eval/chain_eval.py), not independent episodes
env: vista_exp.envs.libero_chains.LiberoChainEnv # the chain adapter: a LIBERO-90 scene (envs/libero_chains.py)
suite: libero_90                # the scenes' suite
scene: LIVING_ROOM_SCENE2       # the scene whose tasks are chained (LIVING_ROOM_SCENE2: five pick-and-place tasks)
chains: 50                      # chains played (chain k starts from the scene's fixed initial state k mod 50)
chains_drawn: 50                # the fixed set drawn; eval.chains plays its first N (as CALVIN plays a prefix of its 1000)
chain_length: 5                 # subtasks per chain (CALVIN: 5); at most the scene's number of tasks
chains_seed: 0                  # seeds the draw of chains (eval/chains.py)
chains_file: null               # a chains file (write_chains layout) to play instead of a draw
steps_per_subtask: 360          # steps each subtask may take (CALVIN: 360)
execute_horizon: 4              # actions executed per predicted chunk (8 = "8-8", 4 = "8-4")
wait_steps: 10                  # steps for objects to settle after the reset (OpenVLA's LIBERO protocol)
wait_action: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0]   # the action held during wait_steps (gripper open)
env_seed: 0                     # seeds the scene's simulator once, at creation
fast_render: true               # the project's fast render settings (the scripted stores' default)
render_size: null               # rendered image side; null = the training store's (policy=expert: 128)
device: auto                    # where the policy runs: auto = cuda when available, else cpu
compile: auto                   # the discrete policy's decode step compiled (models/decoding.py): auto = on the CPU with a C compiler when queries come one at a time (num_envs <= 1, chains), at least 1000 chunks are decoded and the policy holds at most 1 GiB of weights; true; false = the reference loop
