# vista-train: one training stage of VISTA, composed from the groups below.
# Override any group or key on the command line, e.g. `vista-train profile=smoke stage.lr=1e-4`.
defaults:                       # groups composed into this config, in order (later ones override earlier)
  - _self_                      # this file first, so groups and experiments can override its keys
  - paths: default              # filesystem roots
  - data: synthetic             # which episode store and how samples are cut from it
  - model: tiny                 # backbone (and whether it trains fully or through LoRA)
  - head: discrete              # action head
  - tracker: lk                 # which tracker's track store the track-following view reads
  - tracks: default             # track store location and overlay drawing for the track view
  - stage: sft                  # the stage vista-train trains (sft, co_sft; track_dpo / distill with stage.parent)
  - stage@stage0: sft           # vista-run's Stage 0: instruction-following SFT
  - stage@stage1: track_dpo     # vista-run's Stage 1: track-following DPO
  - stage@stage2: distill       # vista-run's Stage 2: SFT with latent distillation
  - distill_loss: cosine        # Stage 2's latent distance: cosine (the paper's default) or l2
  - eval: metaworld             # vista-run's closed-loop evaluation protocol
  - trainer: cpu                # Lightning Trainer settings for the hardware
  - logger: wandb               # where metrics go (wandb offline + csv)
  - profile: cpu                # how big to run it: smoke (CI, seconds), cpu (minutes), gpu (one GPU), paper (the appendix)
  - optional experiment: null   # a file in conf/experiment/: what to run (a paper row, an ablation); its values win over the profile's, the command line's over both

run_name: null                  # how reports name this run (experiment files set it, e.g. vista, openvla_8step)
seed: 0                         # seeds Python, numpy, torch and DataLoader workers
horizon: 8                      # H: actions per predicted chunk (the paper: 8)
threads: null                   # torch CPU threads; null = torch's default
output_dir: ${hydra:runtime.output_dir}   # where this job writes its policy, logs and summary

pipeline:                       # vista-run: the stages chained, each a reusable artifact, then evaluation
  stages: [stage0, stage1, stage2]   # config keys of the stages to chain: VISTA; [stage0] = OpenVLA-8step (or Co-SFT with stage@stage0=co_sft)
  artifacts: ${paths.artifacts}  # artifact store: one folder per (stage, hash of what determines it)
  train: true                   # false = reuse finished artifacts only (a missing one is an error): evaluation-only jobs, e.g. on CPU nodes
  evaluate: true                # evaluate the last stage's policy in the simulator (results.json in the job folder)
  lock_timeout: 86400           # s: how long a job waits for another job training the same artifact (and ranks > 0 for rank 0)

vc:                             # visual conditioning logged during training (paper section 3.2, Figure 4A)
  enabled: true                 # log the VC curve on a fixed set of frames and save it with the stage
  every_n_val: 1                # measure at every n-th validation
  frames: 16                    # fixed frames measured (evenly spaced over the validation split)
  seed: 0                       # seeds the sampled prefixes and the diffusion noise (the same at every check)
  greedy: false                 # true = the prefix a_<tau is decoded greedily instead of sampled
  support: full                 # full = KL over the whole vocabulary; action_bins = over the 256 bin tokens

prompt:                         # prompt templates (the paper's appendix)
  instruction: "What {H} step actions should the robot take to {task}?"   # the paper's instruction prompt; {task} required, {H} = horizon
  track: "The visual trajectory depicts a way to {task}. What {H} step actions should the robot take to follow it?"   # the paper's track-following prompt
  wrapper: "In: {prompt}\nOut: "  # OpenVLA's chat wrapper around either prompt

hydra:                          # Hydra's own settings
  callbacks:                    # Hydra callbacks
    output_guard:               # on a user error the command removes only what it created (vista_exp/outputs.py)
      _target_: vista_exp.outputs.OutputGuard   # the callback class
    slurm_request_check:        # a SLURM sweep asking more than a node has stops before submitting (vista_exp/slurm.py)
      _target_: vista_exp.slurm.SlurmRequestCheck   # the callback class
  run:                          # single-run output
    dir: outputs/${now:%Y-%m-%d}/${now:%H-%M-%S}   # a single run's job folder
  sweep:                        # multirun output
    dir: multirun/${now:%Y-%m-%d}/${now:%H-%M-%S}  # a multirun's folder
    subdir: ${hydra.job.num}                        # one job folder per sweep point
  job:                          # per-job behaviour
    chdir: false                # keep the caller's working directory (relative data paths stay valid)
