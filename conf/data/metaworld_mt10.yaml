# Meta-World MT10 with scripted-expert demonstrations (vista-demos data=metaworld_mt10).
defaults:                       # composed in order
  - schema/episodes@_here_      # its keys' types and ranges (vista_exp/schema.py), under this file's values
  - _self_                      # then this file
name: metaworld_mt10            # dataset name (used in run names and reports)
suite: metaworld_mt10           # simulator suite for demonstrations and evaluation
env: vista_exp.envs.metaworld_env.MetaWorldEnv # the simulator adapter that plays data.suite (a SimEnv subclass)
tasks: null                     # list of task names; null = every task of the suite
render_size: 128                # rendered image side in pixels
path: ${paths.data_root}/metaworld_mt10_${data.render_size}px   # episode store folder
action_dim: 4                   # end-effector xyz delta + gripper, in [-1, 1]
camera: image                   # the adapter's main camera (Meta-World's "corner", rotated upright)
action_norm_mask: [true, true, true, false]   # BOUNDS_Q99 per dimension; the gripper (last) is not normalized
val_fraction: 0.1               # share of episodes (not frames) held out for validation
batch_size: 8                   # global batch: samples per optimizer step over all devices and accumulated passes
max_per_device_batch: null      # most samples one device takes per pass; more are accumulated (null = global batch / devices)
val_batch_size: 8               # samples per validation pass on each device
num_workers: 2                  # DataLoader worker processes
augment: false                  # OpenVLA's image augmentation (random crop 0.9 area, colour jitter)
