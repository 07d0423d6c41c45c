# OpenCV pyramidal Lucas-Kanade on the CPU (the default); a forward-backward check marks points invisible.
defaults:                       # composed in order
  - schema/lk@_here_            # its keys' types and ranges (vista_exp/schema.py), under this file's values
  - _self_                      # then this file
name: lk                        # backend name (also names the track store folder)
win_size: 15                    # search window side in pixels at each pyramid level
max_level: 3                    # pyramid levels above the full image
fb_threshold: 1.0               # px: a step whose backward track misses its start by more is lost from then on
