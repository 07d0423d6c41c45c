# Stage 1: DPO on the track-following task with in-batch preference pairs; the reference is the Stage 0 model.
defaults:                       # starts from the Stage 0 settings
  - sft                         # schedule, batch and step keys
  - /model/lora@lora: all_linear   # the adapter this stage trains (always LoRA, r = 32, on the Stage 0 weights; lm_only: the LM alone)
  - _self_                      # then the overrides below
name: track_dpo                 # stage type
lr: 1e-5                        # Adam learning rate, constant (the paper: 1e-5)
beta: 0.1                       # DPO temperature (the paper's alpha = 0.1)
pairing: neighbour              # neighbour = the paper's in-batch pairs (b with b^1); other_episode = never two chunks of one episode
prefix_sharing: true            # score chosen and rejected in one pass over [prefix, chosen, rejected] (a 4D mask)
val_decode: false               # (unused by this stage)
head: discrete                  # DPO scores action-token likelihoods: always the discrete head
