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
  - stage: sft                  # training stage (Stage 0 SFT)
  - trainer: cpu                # Lightning Trainer settings for the hardware
  - logger: wandb               # where metrics go (wandb offline + csv)
  - optional experiment: null   # a file in conf/experiment/: what to run (a paper row, an ablation)
  - profile: cpu                # how big to run it, applied last: smoke (CI, seconds), cpu (minutes)

seed: 0                         # seeds Python, numpy, torch and DataLoader workers
horizon: 8                      # H: actions per predicted chunk (the paper: 8)
threads: null                   # torch CPU threads; null = torch's default
output_dir: ${hydra:runtime.output_dir}   # where this job writes its policy, logs and summary

prompt:                         # prompt templates (the paper's appendix)
  instruction: "What {H} step actions should the robot take to {task}?"   # the paper's instruction prompt; {task} required, {H} = horizon
  track: "The visual trajectory depicts a way to {task}. What {H} step actions should the robot take to follow it?"   # the paper's track-following prompt
  wrapper: "In: {prompt}\nOut: "  # OpenVLA's chat wrapper around either prompt

hydra:                          # Hydra's own settings
  run:                          # single-run output
    dir: outputs/${now:%Y-%m-%d}/${now:%H-%M-%S}   # a single run's job folder
  sweep:                        # multirun output
    dir: multirun/${now:%Y-%m-%d}/${now:%H-%M-%S}  # a multirun's folder
    subdir: ${hydra.job.num}                        # one job folder per sweep point
  job:                          # per-job behaviour
    chdir: false                # keep the caller's working directory (relative data paths stay valid)
