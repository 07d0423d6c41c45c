defaults:                       # composed in order
  - schema/roots@_here_         # its keys' types and ranges (vista_exp/schema.py), under this file's values
  - _self_                      # then this file
data_root: ${oc.env:VISTA_DATA,data}   # root of the episode stores (env VISTA_DATA overrides)
artifacts: ${oc.env:VISTA_ARTIFACTS,artifacts}   # root of the stage artifact store (env VISTA_ARTIFACTS overrides)
