# Meta-World MT50 with scripted-expert demonstrations (vista-demos data=metaworld_mt50): the prior's suite
# (experiments/metaworld_prior), every key as MT10's but these.
defaults:                       # composed in order
  - metaworld_mt10@_here_       # MT10's simulator, camera, action convention, batching
  - _self_                      # then this file
name: metaworld_mt50            # dataset name (used in run names and reports)
suite: metaworld_mt50           # simulator suite for demonstrations and evaluation
path: ${paths.data_root}/metaworld_mt50_${data.render_size}px   # episode store folder
