# vista-run: VISTA's stages chained (each a reusable, content-addressed artifact), then closed-loop evaluation.
# Override any group or key on the command line, e.g. `vista-run profile=smoke stage2.gamma=0`.
defaults:                       # composed in order (later ones override earlier)
  - _self_                      # this file first, so groups and experiments can override its keys
  - common/training@_here_      # the groups and keys vista-run shares with vista-train (conf/common/training.yaml)
  - stage@stage0: sft           # Stage 0: instruction-following SFT
  - stage@stage1: track_dpo     # Stage 1: track-following DPO
  - stage@stage2: distill       # Stage 2: SFT with latent distillation
  - eval: metaworld             # the closed-loop evaluation protocol
  - profile: cpu                # how big to run it: smoke (CI, seconds), cpu (minutes), gpu (one GPU), paper (the appendix)
  - optional profile/run@_global_: ${profile}   # the profile's settings of the three stages and the evaluation (conf/profile/run/<profile>.yaml)
  - optional experiment: null   # a file in conf/experiment/: what to run (a paper row, an ablation); its values win over the profile's, the command line's over both

pipeline:                       # vista-run: the stages chained, each a reusable artifact, then evaluation
  stages: [stage0, stage1, stage2]   # config keys of the stages to chain: VISTA; [stage0] = OpenVLA-8step (or Co-SFT with stage@stage0=co_sft)
  artifacts: ${paths.artifacts}  # artifact store: one folder per (stage, hash of what determines it)
  train: true                   # false = reuse finished artifacts only (a missing one is an error): evaluation-only jobs, e.g. on CPU nodes
  evaluate: true                # evaluate the last stage's policy in the simulator (results.json in the job folder)
  lock_timeout: 86400           # s: how long a job waits for another job training the same artifact (and ranks > 0 for rank 0)

