# CoTracker3 (offline), optional: pip install git+https://github.com/facebookresearch/co-tracker
defaults:                       # composed in order
  - schema/learned@_here_       # its keys' types and ranges (vista_exp/schema.py), under this file's values
  - _self_                      # then this file
name: cotracker                 # backend name (also names the track store folder)
weights: null                   # path to the local checkpoint (scaled_offline.pth from the facebook/cotracker3 model page)
device: auto                    # cuda when available, else cpu; or name one
