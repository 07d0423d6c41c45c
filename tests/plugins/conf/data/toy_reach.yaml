# Demonstrations of the plug-in simulator (tests/plugins/toy_plugins/simulator.py) by its scripted expert.
name: toy_reach                 # dataset name
suite: toy_reach                # the adapter's suite
env: toy_plugins.simulator.ReachDotEnv   # the simulator adapter, from PYTHONPATH
tasks: null                     # every task of the suite
render_size: 32                 # rendered image side in pixels
path: ${paths.data_root}/toy_reach   # episode store folder
action_dim: 3                   # dx, dy, gripper
camera: image                   # the adapter's only camera
action_norm_mask: [true, true, false]   # BOUNDS_Q99 on the motion; the gripper is not normalized
val_fraction: 0.1               # share of episodes held out for validation
batch_size: 8                   # global batch
max_per_device_batch: null      # no cap per device
val_batch_size: 8               # samples per validation pass
num_workers: 0                  # load in the main process
augment: false                  # no image augmentation
