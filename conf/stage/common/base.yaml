# The keys every stage has (each stage file in conf/stage/ starts from these): where it starts, how long and
# how big it trains, its optimizer and schedule, and what the pipeline must prepare for it.
parent: null                    # policy folder to start from; null = a fresh backbone (Stage 0)
head: null                      # null = the run's head group; a head node otherwise (`/head@head: discrete` in a stage's defaults, `+head@stage0.head=oft` on the command line)
lr: 5e-4                        # Adam learning rate, constant (the paper: 5e-4)
weight_decay: 0.0               # Adam weight decay
schedule: constant              # constant (the paper) | cosine (linear warm-up, then cosine decay to min_lr_ratio * lr)
warmup_steps: 0                 # cosine only: steps of linear warm-up
min_lr_ratio: 0.1               # cosine only: final learning rate as a fraction of lr
max_steps: null                 # optimizer steps; null = trainer.max_steps
epochs: null                    # passes over the stage's training samples instead (the paper's CALVIN Stages 1-2); steps = ceil(epochs x samples / global batch)
batch_size: null                # global batch: samples per optimizer step over all devices and accumulated passes; null = data.batch_size
checkpoint_every: 1000          # optimizer steps between mid-stage checkpoints (a killed stage resumes from the last); null = only on SIGTERM
needs_parent: false             # true = starts from the previous stage's policy (stage.parent, or vista-run's chain), with a new LoRA adapter (the stage's lora key)
needs_tracks: false             # true = reads the track store (vista-run annotates the episodes first)
paired_batch: false             # true = the batch is cut into in-batch pairs (b, b^1): the global batch and each device's share must be even
vc_view: plain                  # the view the visual-conditioning callback measures: plain (instruction prompt) or track (overlay + track prompt)
datamodule:                     # the samples the stage trains on: a LightningDataModule class of data/datamodule.py's interface
  _target_: vista_exp.data.datamodule.InstructionDataModule   # plain frames with the instruction prompt
