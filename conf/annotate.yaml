# vista-annotate: point tracks for every episode of a store, kept per frame in a track store.
defaults:                       # groups composed into this config, in order (later ones override earlier)
  - _self_                      # this file first, so groups and experiments can override its keys
  - paths: default              # filesystem roots
  - data: metaworld_mt10        # the episode store to annotate
  - tracker: lk                 # tracker backend: lk, sim_oracle, cotracker, tapnext
  - tracks: default             # segmenting, filters, sampling and drawing
  - optional experiment: null   # an experiment file fixing the data

horizon: 8                      # H: the default track length L

hydra:                          # Hydra's own settings
  callbacks:                    # Hydra callbacks
    output_guard:               # on a user error the command removes only what it created (vista_exp/outputs.py)
      _target_: vista_exp.outputs.OutputGuard   # the callback class
  run:                          # single-run output
    dir: outputs/annotate/${now:%Y-%m-%d}/${now:%H-%M-%S}   # this command's log folder
  job:                          # per-job behaviour
    chdir: false                # keep the caller's working directory
