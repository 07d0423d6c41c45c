# @package _global_
# OpenVLA-1step baseline: Stage 0 SFT predicting one action per query.
run_name: openvla_1step         # how reports name this run
horizon: 1                      # H = 1
prompt:                         # prompt overrides
  instruction: "What action should the robot take to {task}?"   # OpenVLA's own single-action prompt
pipeline:                       # pipeline overrides
  stages: [stage0]              # Stage 0 only
eval:                           # evaluation overrides
  execute_horizon: 1            # one action per query ("1-1")
