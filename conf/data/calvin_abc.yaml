# CALVIN ABC->D: the training split of scenes A, B and C, imported with `vista-import calvin SRC OUT`
# (one episode per language-annotated window, at most 64 frames). Evaluation: eval=calvin (chains in scene D).
defaults:                       # composed in order
  - schema/episodes@_here_      # its keys' types and ranges (vista_exp/schema.py), under this file's values
  - _self_                      # then this file
name: calvin_abc                # dataset name (used in run names, reports and profile=paper's CALVIN schedule)
suite: null                     # no vista-demos suite: CALVIN's data is imported, its evaluation is eval=calvin's chains
env: null                       # no simulator adapter for episodes (eval=calvin names its chain adapter)
tasks: null                     # every annotated task
render_size: 200                # CALVIN's static camera is 200 x 200 (the store records it)
path: ${paths.data_root}/calvin_abc   # episode store folder (vista-import calvin's OUT)
action_dim: 7                   # relative end-effector position (3), orientation (3), gripper (+1 open, -1 close)
camera: image                   # the static camera (rgb_static)
action_norm_mask: [true, true, true, true, true, true, false]   # BOUNDS_Q99 per dimension; the gripper (last) is not normalized
track_segment_length: null      # tracks over each whole window (the paper's CALVIN tracks; LIBERO: 32-frame segments)
val_fraction: 0.0               # every window trains (CALVIN's validation split is scene D, the evaluation scene)
batch_size: 8                   # global batch: samples per optimizer step over all devices and accumulated passes
max_per_device_batch: null      # most samples one device takes per pass; more are accumulated (null = global batch / devices)
val_batch_size: 8               # samples per validation pass on each device
num_workers: 2                  # DataLoader worker processes
augment: false                  # OpenVLA's image augmentation (random crop 0.9 area, colour jitter)
