# What vista-train (conf/train.yaml) and vista-run (conf/run.yaml) share: the groups a training job composes, and
# the keys of the job itself. Each command's file adds its stages, then the profile and the experiment.
defaults:                       # groups composed into this config, in order (later ones override earlier)
  - _self_                      # this file first, so groups and experiments can override its keys
  - /paths: default             # filesystem roots
  - /data: synthetic            # which episode store and how samples are cut from it
  - /model: tiny                # backbone (and whether it trains fully or through LoRA)
  - /head: discrete             # action head
  - /tracker: lk                # which tracker's track store the track-following view reads
  - /tracks: default            # track store location and overlay drawing for the track view
  - /distill_loss: cosine       # Stage 2's latent distance: cosine (the paper's default) or l2
  - /trainer: cpu               # Lightning Trainer settings for the hardware
  - /logger: wandb              # where metrics go (wandb offline + csv)

run_name: null                  # how reports name this run (experiment files set it, e.g. vista, openvla_8step)
seed: 0                         # seeds Python, numpy, torch and DataLoader workers
horizon: 8                      # H: actions per predicted chunk (the paper: 8)
threads: null                   # torch CPU threads; null = torch's default
output_dir: ${hydra:runtime.output_dir}   # where this job writes its policy, logs and summary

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
