# Evaluation in the plug-in simulator: fresh seeded resets, its 40-step budget.
defaults:                       # composed in order
  - metaworld                   # the framework's seeded-reset protocol (conf/eval/metaworld.yaml)
  - _self_                      # then this file
env: toy_plugins.simulator.ReachDotEnv   # the simulator adapter, from PYTHONPATH
max_steps: null                 # null = the suite's budget (40)
wait_action: [0.0, 0.0, -1.0]   # three numbers: the adapter's action
