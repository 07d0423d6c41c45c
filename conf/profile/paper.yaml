# @package _global_
# The appendix's LIBERO training configurations (Table "VISTA Training Configurations"). Every batch is the global
# batch of the paper's A100s; any devices x nodes split it (per-device batch = global / world, data.max_per_device_batch
# caps it and the rest is accumulated). CALVIN ABC->D (data=calvin_abc) takes the appendix's CALVIN rows: Stage 0
# 200K steps, Stages 1 and 2 in epochs over the store's samples; other suites take the LIBERO-Spatial schedule.
paper_steps:                    # optimizer steps per suite (data.name), from the appendix
  stage0: {libero_spatial: 60000, libero_object: 60000, libero_goal: 60000, libero_10: 80000, calvin_abc: 200000}   # Stage 0: 80K for LIBERO-Long, 200K for CALVIN
  stage2: {libero_spatial: 20000, libero_object: 30000, libero_goal: 20000, libero_10: 30000}   # Stage 2: 20K Spatial, Goal; 30K Object, Long
paper_epochs:                   # CALVIN's Stages 1 and 2 are given in epochs (steps = ceil(epochs x samples / global batch))
  stage1: {calvin_abc: 5}       # Stage 1: 5 epochs
  stage2: {calvin_abc_discrete: 12, calvin_abc_oft: 6}   # Stage 2: 12 epochs (VISTA), 6 (VISTA-OFT); keyed <data>_<head>
paper_batches:                  # global batches that differ from LIBERO's
  stage1: {calvin_abc: 48}      # Stage 1: 48 on CALVIN (LIBERO: 16)
  stage2: {calvin_abc_oft: 64}  # Stage 2: 64 for VISTA-OFT on CALVIN (otherwise 96)
paper_render: {calvin_abc: 200}  # px: the data's frame side where it is not LIBERO's re-rendered 256 (CALVIN's static camera)
trainer:                        # Lightning Trainer overrides
  max_steps: ${oc.select:paper_steps.stage0.${data.name},60000}   # Stage 0 steps for the suite
  val_check_interval: 5000      # validate every this many steps (only when data.val_fraction > 0)
data:                           # data overrides
  batch_size: 128               # Stage 0 global batch (the paper: 128, on 8 GPUs)
  render_size: ${oc.select:paper_render.${data.name},256}   # OpenVLA re-renders LIBERO at 256 px; CALVIN keeps its 200
  val_fraction: 0.0             # every demonstration trains, as in the paper (e.g. data.val_fraction=0.05 for a validation split)
  num_workers: 8                # DataLoader worker processes
model:                          # model overrides
  image_size: 224               # model input side in pixels (OpenVLA: 224)
