"""Point tracks for the track-following task: segmenting, filters (and, later, trackers and overlays)."""
