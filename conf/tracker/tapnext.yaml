# TAPNext / BootsTAPNext (PyTorch), optional: pip install git+https://github.com/google-deepmind/tapnet
name: tapnext                   # backend name (also names the track store folder)
weights: null                   # path to the local .npz checkpoint (bootstapnext_ckpt.npz)
device: auto                    # cuda when available, else cpu; or name one
resolution: 256                 # px: the model's input side (frames are resized, tracks scaled back)
