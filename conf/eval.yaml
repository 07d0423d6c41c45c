# vista-eval: closed-loop evaluation of a trained policy in a simulator.
defaults:                       # groups composed into this config, in order (later ones override earlier)
  - _self_                      # this file first, so groups and experiments can override its keys
  - paths: default              # filesystem roots
  - eval: metaworld             # the protocol: which states, how many episodes, RHC, step limits

policy: ???                     # folder of a trained policy (a training job's policy/); required
model:                          # a policy trained from a released snapshot (model=openvla_7b, prismatic_tiny)
  path: null                    # where that snapshot is now, if it moved since training; null = where policy.json says (relative to the policy; its fingerprint must match)
output_dir: ${hydra:runtime.output_dir}   # where results.json, results.md and videos/ go

hydra:                          # Hydra's own settings
  callbacks:                    # Hydra callbacks
    output_guard:               # on a user error the command removes only what it created (vista_exp/outputs.py)
      _target_: vista_exp.outputs.OutputGuard   # the callback class
    slurm_request_check:        # a SLURM sweep asking more than a node has stops before submitting (vista_exp/slurm.py)
      _target_: vista_exp.slurm.SlurmRequestCheck   # the callback class
  run:                          # single-run output
    dir: outputs/eval/${now:%Y-%m-%d}/${now:%H-%M-%S}   # a single evaluation's folder
  sweep:                        # multirun output
    dir: multirun/eval/${now:%Y-%m-%d}/${now:%H-%M-%S}  # a multirun's folder
    subdir: ${hydra.job.num}    # one folder per sweep point
  job:                          # per-job behaviour
    chdir: false                # keep the caller's working directory
