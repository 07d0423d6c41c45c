# The prior's task split of Meta-World MT50 (experiments/metaworld_prior/run_pretrain.py reads it; the README
# lists it). The prior trains on every MT50 task that is in neither list below (43 tasks).
study:                          # the study's evaluation tasks (experiments/metaworld_study): never in the prior's data
  - button-press-topdown-v3
  - window-open-v3
held_out:                       # a generalisation check: each has a near relative in the training tasks (its opposite motion or a variant)
  - drawer-close-v3             # drawer-open-v3 trains
  - faucet-close-v3             # faucet-open-v3 trains
  - handle-pull-v3              # handle-press-v3 and handle-pull-side-v3 train
  - plate-slide-back-v3         # plate-slide-v3 and plate-slide-back-side-v3 train
  - reach-wall-v3               # reach-v3 trains
