# CoTracker3 (offline), optional: pip install git+https://github.com/facebookresearch/co-tracker
name: cotracker                 # backend name (also names the track store folder)
weights: null                   # path to the local checkpoint (scaled_offline.pth from the facebook/cotracker3 model page)
device: auto                    # cuda when available, else cpu; or name one
