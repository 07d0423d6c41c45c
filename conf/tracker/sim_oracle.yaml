# Exact tracks from simulator state recorded with the demonstrations (`vista-demos demos.oracle=true`).
defaults:                       # composed in order
  - schema/sim_oracle@_here_    # its keys' types and ranges (vista_exp/schema.py), under this file's values
  - _self_                      # then this file
name: sim_oracle                # backend name (also names the track store folder)
occlusion_tol: 0.01             # m: a point is hidden when a surface is nearer than its depth minus this
occlusion_rel: 0.01             # extra tolerance as a fraction of the point's depth
