# Generated episodes (vista-synthetic): tests and the offline demo only, never a benchmark.
defaults:                       # composed in order
  - schema/episodes@_here_      # its keys' types and ranges (vista_exp/schema.py), under this file's values
  - _self_                      # then this file
name: synthetic                 # dataset name (used in run names and reports)
suite: null                     # simulator suite (none: generated offline)
env: null                       # simulator adapter (none: generated offline)
tasks: null                     # tasks of the suite (none)
render_size: null               # rendered image side in pixels (set by vista-synthetic --image-size)
path: ${paths.data_root}/synthetic   # episode store folder
action_dim: 7                   # declared action dimension; must match the store
camera: image                   # which camera of the store the policy sees
action_norm_mask: [true, true, true, true, true, true, false]   # BOUNDS_Q99 per dimension; the gripper (last) is not normalized
val_fraction: 0.1               # share of episodes (not frames) held out for validation
batch_size: 8                   # global batch: samples per optimizer step over all devices and accumulated passes
max_per_device_batch: null      # most samples one device takes per pass; more are accumulated (null = global batch / devices)
val_batch_size: 8               # samples per validation pass on each device
num_workers: 2                  # DataLoader worker processes
augment: false                  # OpenVLA's image augmentation (random crop 0.9 area, colour jitter)
