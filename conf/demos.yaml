# vista-demos: scripted-expert demonstrations written into an episode store.
defaults:                       # groups composed into this config, in order (later ones override earlier)
  - _self_                      # this file first, so groups and experiments can override its keys
  - paths: default              # filesystem roots
  - data: metaworld_mt10        # the suite, tasks, render size and output store
  - optional experiment: null   # an experiment file fixing the data it trains on

demos:                          # demonstration generation
  per_task: 20                  # successful episodes to keep per task
  block: 10                     # episodes per shard: the unit a re-run skips when it is already written
  workers: 2                    # parallel processes, one environment each
  seed_base: 0                  # first reset seed; task k, block b use seed_base + 100000 k + 1000 b onwards
  max_attempts: 3.0             # give up on a block after this many attempts per kept episode
  drop_noops: true              # drop no-op steps by OpenVLA's rule (translation+rotation ~0, gripper unchanged)
  compression: lzf              # HDF5 image compression (lzf, gzip or null)
  oracle: false                 # also record depth, segmentation and body poses per frame for tracker=sim_oracle (about 2x the store size)

hydra:                          # Hydra's own settings
  callbacks:                    # Hydra callbacks
    output_guard:               # on a user error the command removes only what it created (vista_exp/outputs.py)
      _target_: vista_exp.outputs.OutputGuard   # the callback class
  run:                          # single-run output
    dir: outputs/demos/${now:%Y-%m-%d}/${now:%H-%M-%S}   # this command's log folder
  job:                          # per-job behaviour
    chdir: false                # keep the caller's working directory
