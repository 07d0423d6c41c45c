# Track annotation and the track-following view (paper section 4.1 and the appendix "Visual Track Generation").
defaults:                       # composed in order
  - schema/tracks@_here_        # its keys' types and ranges (vista_exp/schema.py), under this file's values
  - _self_                      # then this file
path: ${data.path}/tracks/${tracker.name}   # the track store, beside the episode store it annotates
camera: null                    # camera to track and overlay; null = the store's first camera
segment_length: ${oc.select:data.track_segment_length,32}   # frames tracked together (LIBERO style: 32); null = the whole episode (CALVIN style: data=calvin_abc sets it)
segment_stride: 16              # frames between segment starts; frame t uses the segment whose first half holds it
max_whole_episode: 64           # frames: the longest episode tracked whole when segment_length is null
grid: 30                        # query grid side on each segment's first frame (30 -> N = 900 points)
length: null                    # L: future frames per drawn track; null = the horizon H
n_tracks: 16                    # n: active tracks sampled per frame (fewer when fewer are active)
seed: 0                         # seeds the per-episode track sampling
filters:                        # active-track filters over the tracked segment, in pixels of a reference_size frame
  reference_size: 256           # px: the frame side the thresholds are stated for (the paper's 256-px LIBERO frames); scaled to the store's frames
  min_mean_disp: 2.0            # px: drop points whose mean frame-to-frame displacement is lower (the paper: 2)
  min_moving_frac: 0.25         # drop points moving more than min_mean_disp px in fewer than this share of steps
  max_jump: 10.0                # px: drop points with any single step longer (tracking errors)
  norm: l1                      # displacement norm: l1 (the paper's "L1 moving distance") or l2
on_empty: keep                  # frames with no active track: keep (plain image, track prompt) or skip
line_width: 2                   # px: overlay polyline width
arrow_tip: 0.3                  # arrowhead length as a fraction of the last segment
workers: 2                      # parallel annotation processes (one episode each)
previews: 4                     # overlay preview PNGs written by vista-annotate
