# TAPNext / BootsTAPNext (PyTorch), optional: pip install git+https://github.com/google-deepmind/tapnet
defaults:                       # composed in order
  - schema/tapnext@_here_       # its keys' types and ranges (vista_exp/schema.py), under this file's values
  - _self_                      # then this file
name: tapnext                   # backend name (also names the track store folder)
weights: null                   # path to the local .npz checkpoint (bootstapnext_ckpt.npz)
device: auto                    # cuda when available, else cpu; or name one
resolution: 256                 # px: the model's input side (frames are resized, tracks scaled back)
