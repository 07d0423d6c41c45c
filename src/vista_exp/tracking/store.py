"""The track store: per-frame sampled tracks beside an episode store (tracks are stored, overlays drawn at load).

<tracks.path>/meta.json                  format, the settings that made it, the episode store it annotates
<tracks.path>/episodes/<shard>__<demo>.npz   one file per episode, written atomically:
    points  [T, n, L, 2] float32   pixel (x, y) of n sampled tracks over L future frames, per frame t
    visible [T, n, L] bool         False where a point is hidden or the track is padding
    count   [T] int16              tracks kept for frame t (<= n; 0 flags a frame with no active track)
    active  [T] int16              active tracks the frame could choose from
<tracks.path>/summary.json, histogram.png, previews/*.png   written by `vista-annotate`
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from vista_exp.data.store import EpisodeStore
from vista_exp.errors import VistaError
from vista_exp.fileio import atomic_path, read_json

FORMAT = "vista-tracks"
ARRAYS = ("points", "visible", "count", "active")


def episode_file(root: str | os.PathLike, key: str) -> Path:
    """Where the tracks of the episode named `key` ('<shard>/<demo>') live."""
    return Path(root) / "episodes" / (key.replace("/", "__") + ".npz")


def write_episode_tracks(root: str | os.PathLike, key: str, arrays: dict[str, np.ndarray]) -> Path:
    final = episode_file(root, key)
    final.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(final) as tmp:
        with open(tmp, "wb") as f:
            np.savez(f, **{k: arrays[k] for k in ARRAYS})
    return final


class TrackStore:
    """Read access: the sampled tracks of (episode, frame) of the episode store it was made from."""

    def __init__(self, root: str | os.PathLike, episodes: EpisodeStore):
        self.root = Path(root)
        meta_path = self.root / "meta.json"
        if not meta_path.exists():
            raise VistaError(
                f"no track store at '{self.root}'",
                f"annotate the episodes first: `vista-annotate data.path={episodes.root}` (tracks.path picks the folder)",
            )
        self.meta = read_json(meta_path)
        if self.meta.get("format") != FORMAT:
            raise VistaError(f"'{meta_path}' is not a track store", "point tracks.path at a folder written by vista-annotate")
        self.episodes = episodes
        self._data: list[dict[str, np.ndarray]] = []
        for e in range(len(episodes)):
            key, length = episodes.key(e), episodes.lengths[e]
            path = episode_file(self.root, key)
            if not path.exists():
                raise VistaError(
                    f"the track store at '{self.root}' has no tracks for episode {key} of '{episodes.root}': "
                    "the track data does not pair with the instruction data",
                    f"run `vista-annotate data.path={episodes.root} tracks.path={self.root}` (it resumes and fills the gaps)",
                )
            with np.load(path) as z:
                arrays = {k: z[k] for k in ARRAYS}
            if len(arrays["count"]) != length:
                raise VistaError(
                    f"episode {key} has {length} frames but its tracks cover {len(arrays['count'])}: "
                    "the track data does not pair with the instruction data",
                    f"delete {path} and re-run vista-annotate, or point tracks.path at the store made for '{episodes.root}'",
                )
            self._data.append(arrays)

    def tracks(self, episode: int, t: int) -> tuple[np.ndarray, np.ndarray]:
        """points [k, L, 2] and visibility [k, L] of frame t (k = 0 for a frame without tracks)."""
        d = self._data[episode]
        k = int(d["count"][t])
        return d["points"][t, :k], d["visible"][t, :k]

    def count(self, episode: int) -> np.ndarray:
        """[T] tracks per frame of one episode."""
        return self._data[episode]["count"]
