# vista-train: one training stage of VISTA, composed from the groups below.
# Override any group or key on the command line, e.g. `vista-train profile=smoke stage.lr=1e-4`.
defaults:                       # composed in order (later ones override earlier)
  - _self_                      # this file first, so groups and experiments can override its keys
  - common/training@_here_      # the groups and keys vista-train shares with vista-run (conf/common/training.yaml)
  - stage: sft                  # the stage to train: sft, co_sft; track_dpo / distill with stage.parent
  - profile: cpu                # how big to run it: smoke (CI, seconds), cpu (minutes), gpu (one GPU), paper (the appendix)
  - optional profile/train@_global_: ${profile}   # the profile's settings of the stage (conf/profile/train/<profile>.yaml)
  - optional experiment: null   # a file in conf/experiment/ (metaworld_demo); its values win over the profile's, the command line's over both
