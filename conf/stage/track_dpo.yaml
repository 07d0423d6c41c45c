# Stage 1: DPO on the track-following task with in-batch preference pairs; the reference is the Stage 0 model.
defaults:                       # composed in order
  - schema/track_dpo@_here_     # its keys' types and ranges (vista_exp/schema.py), under this file's values
  - common/base@_here_          # the keys every stage has (conf/stage/common/base.yaml)
  - /model/lora@lora: all_linear   # the adapter this stage trains (always LoRA, r = 32, on the Stage 0 weights; lm_only: the LM alone)
  - /head@head: discrete        # DPO scores action-token likelihoods: always the discrete head
  - _self_                      # then this file
name: track_dpo                 # stage name
lr: 1e-5                        # Adam learning rate, constant (the paper: 1e-5)
beta: 0.1                       # DPO temperature (the paper's alpha = 0.1)
pairing: neighbour              # neighbour = the paper's in-batch pairs (b with b^1); other_episode = never two chunks of one episode
prefix_sharing: true            # score chosen and rejected in one pass over [prefix, chosen, rejected] (a 4D mask)
needs_parent: true              # the Stage 0 policy is both the starting point and the frozen reference
needs_tracks: true              # trains on track-overlaid frames
paired_batch: true              # chosen = b's own chunk, rejected = its pair's (b^1)
vc_view: track                  # Figure 4A measures Stage 1 on track images
datamodule:                     # overlaid frames with the track prompt
  _target_: vista_exp.data.datamodule.TrackDataModule   # the track-following samples
module:                         # the LightningModule this stage trains, built as _target_(vla, **the other keys)
  _target_: vista_exp.stages.TrackDPOModule   # DPO against the frozen parent
  lr: ${..lr}                   # the stage's keys, passed on
  beta: ${..beta}               # (as above)
  pairing: ${..pairing}         # (as above)
  prefix_sharing: ${..prefix_sharing}   # (as above)
  weight_decay: ${..weight_decay}   # (as above)
  schedule: ${..schedule}       # (as above)
  warmup_steps: ${..warmup_steps}   # (as above)
  min_lr_ratio: ${..min_lr_ratio}   # (as above)
