"""The episode store: HDF5 shards in the LIBERO/robomimic layout plus JSON metadata.

A store is a folder:

    <root>/meta.json          format, declared action_dim, cameras
    <root>/stats.json         per-dimension action statistics (q01/q99, min/max, mean/std)
    <root>/<shard>.hdf5       data/demo_<i>/obs/<camera> [T,H,W,3] uint8, data/demo_<i>/actions [T,D] float32,
                              demo attributes: language, task, success, source, seed (-1: none)

Shards are written whole to a temporary file and renamed, so a crashed writer leaves no shard
behind and parallel writers (one shard each, e.g. one per task or worker) never share a file.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import h5py
import numpy as np

from vista_exp.actions.stats import ActionStats
from vista_exp.errors import VistaError
from vista_exp.fileio import FailLateFile, atomic_path, read_json, write_json
from vista_exp.outputs import claim_folder, not_ours

FORMAT = "vista-episodes"
VERSION = 1
SHARD_SUFFIX = ".hdf5"


@dataclass
class Episode:
    """One demonstration. images: camera -> [T,H,W,3] uint8; actions [T,D] float32."""

    images: dict[str, np.ndarray]
    actions: np.ndarray
    language: str
    task: str
    success: bool = True
    source: str = "scripted"
    seed: int = -1
    extra: dict[str, np.ndarray] = field(default_factory=dict)  # per-step arrays [T, ...] (states, proprio)

    def __len__(self) -> int:
        return int(self.actions.shape[0])


def validate_episode(ep: Episode, action_dim: int, cameras: list[str]) -> None:
    """Reject episodes that would silently corrupt training."""
    a = np.asarray(ep.actions)
    if a.ndim != 2 or a.shape[1] != action_dim:
        raise VistaError(
            f"episode '{ep.task}' has actions of shape {a.shape}, but the store declares action_dim={action_dim}",
            f"write actions as [T, {action_dim}] or create the store with action_dim={a.shape[-1] if a.ndim else '?'}",
        )
    if a.shape[0] == 0:
        raise VistaError(f"episode '{ep.task}' has no steps", "drop empty episodes before writing")
    if not np.isfinite(a).all():
        bad = int((~np.isfinite(a)).any(1).sum())
        raise VistaError(
            f"episode '{ep.task}' has NaN or inf in the actions of {bad} step(s)",
            "drop or repair those steps before writing; the store only keeps finite actions",
        )
    for cam in cameras:
        img = ep.images.get(cam)
        if img is None:
            raise VistaError(f"episode '{ep.task}' has no images for camera '{cam}'", f"pass images for every declared camera: {cameras}")
        if img.dtype != np.uint8 or img.ndim != 4 or img.shape[-1] != 3 or img.shape[0] != a.shape[0]:
            raise VistaError(
                f"camera '{cam}' of episode '{ep.task}' has images {img.dtype}{list(img.shape)}, expected uint8 [{a.shape[0]},H,W,3]",
                "give one RGB uint8 frame per action",
            )


class EpisodeStore:
    """Read access to a store: random access by (episode, frame); h5py files open lazily per process."""

    def __init__(self, root: str | os.PathLike):
        self.root = Path(root)
        meta_path = self.root / "meta.json"
        if not meta_path.exists():
            raise VistaError(
                f"no episode store at '{self.root}' (missing {meta_path.name})",
                "set data.path to a folder written by vista-demos / vista-synthetic / an importer, or generate it first",
            )
        self.meta = read_json(meta_path)
        if not isinstance(self.meta, dict) or self.meta.get("format") != FORMAT:
            raise VistaError(f"'{meta_path}' is not a {FORMAT} store", "point data.path at an episode store folder")
        if not isinstance(self.meta.get("action_dim"), int) or not isinstance(self.meta.get("cameras"), list):
            raise VistaError(
                f"'{meta_path}' lacks the store's action_dim and cameras",
                "the store's declaration is damaged: write the store again into a new folder",
            )
        self.action_dim: int = int(self.meta["action_dim"])
        self.cameras: list[str] = list(self.meta["cameras"])
        self._index: list[tuple[str, str]] = []  # episode -> (shard file name, demo key)
        self._lengths: list[int] = []
        self._attrs: list[dict] = []
        self._actions: list[np.ndarray] = []
        for shard in self.shards():
            self._read_index(shard)
        self._handles: dict[str, h5py.File] = {}
        self._image_sets: dict[tuple[int, str], h5py.Dataset] = {}  # (episode, camera) -> its images, in _handles' files

    def _read_index(self, shard: Path) -> None:
        """Index one shard's episodes (actions and attributes in memory); a truncated, foreign or damaged shard
        is a VistaError naming it."""
        fix = (
            "delete that shard and write it again (vista-demos regenerates missing shards; an imported store is "
            "re-imported into a new folder)"
        )
        try:
            with h5py.File(shard, "r") as f:
                if "data" not in f:
                    raise VistaError(f"'{shard}' is an HDF5 file without the store's data/demo_<i> groups", fix)
                keys = list(f["data"].keys())
                if any(not (k.startswith("demo_") and k[5:].isdigit()) for k in keys):
                    raise VistaError(f"'{shard}' holds groups other than data/demo_<i> ({sorted(keys)[:3]}...)", fix)
                for key in sorted(keys, key=lambda k: int(k[5:])):
                    demo = f["data"][key]
                    if "actions" not in demo or "obs" not in demo:
                        raise VistaError(f"episode {key} of '{shard}' has no actions or obs", fix)
                    actions = demo["actions"][()].astype(np.float32)
                    if actions.ndim != 2 or actions.shape[1] != self.action_dim:
                        raise VistaError(
                            f"episode {key} of '{shard}' has actions {list(actions.shape)}, but the store "
                            f"declares action_dim={self.action_dim}",
                            fix,
                        )
                    self._index.append((shard.name, key))
                    self._lengths.append(actions.shape[0])
                    self._actions.append(actions)
                    self._attrs.append({k: _py(v) for k, v in demo.attrs.items()})
        except OSError as err:  # h5py: truncated file, wrong signature, unreadable
            raise VistaError(f"'{shard}' is not a readable HDF5 shard ({err})", fix) from None
        self._pid = os.getpid()

    def shards(self) -> list[Path]:
        return self.shard_paths(self.root)

    @staticmethod
    def shard_paths(root: str | os.PathLike) -> list[Path]:
        """The finished shards of the store at root (hidden temporaries of unfinished writes excluded)."""
        return sorted(p for p in Path(root).glob(f"*{SHARD_SUFFIX}") if not p.name.startswith("."))

    def __len__(self) -> int:
        return len(self._index)

    @property
    def lengths(self) -> list[int]:
        return list(self._lengths)

    @property
    def num_frames(self) -> int:
        return int(sum(self._lengths))

    def attrs(self, episode: int) -> dict:
        """language, task, success, source, seed of one episode."""
        return self._attrs[episode]

    def actions(self, episode: int) -> np.ndarray:
        """[T, D] float32 (kept in memory: actions are small)."""
        return self._actions[episode]

    def fingerprint(self) -> str:
        """A hash of what the store holds, not where it is: the meta (image size, rendering, cameras, gripper),
        every episode's key, attributes and actions, and the first, middle and last frame of every episode of
        every camera. Reading every pixel would cost as much as an epoch; changed renders show in those frames
        and in the recorded image size. A store copied or mounted elsewhere keeps its fingerprint."""
        import hashlib

        h = hashlib.sha256()
        h.update(json.dumps({k: v for k, v in self.meta.items() if k not in ("path", "created")}, sort_keys=True, default=str).encode())
        for e in range(len(self)):
            h.update(json.dumps([self._index[e], self._attrs[e]], sort_keys=True, default=str).encode())
            h.update(np.ascontiguousarray(self._actions[e]).tobytes())
            T = self._lengths[e]
            for camera in self.cameras:
                for t in sorted({0, T // 2, T - 1}):
                    h.update(np.ascontiguousarray(self.frame(e, t, camera)).tobytes())
        return h.hexdigest()

    def _file(self, shard: str) -> h5py.File:
        # h5py handles must not cross fork(): DataLoader workers reopen their own
        if os.getpid() != self._pid:
            self._handles, self._image_sets, self._pid = {}, {}, os.getpid()
        if shard not in self._handles:
            self._handles[shard] = h5py.File(self.root / shard, "r")
        return self._handles[shard]

    def frame(self, episode: int, t: int, camera: str | None = None) -> np.ndarray:
        """One image [H, W, 3] uint8."""
        camera = camera or self.cameras[0]
        if camera not in self.cameras:
            raise VistaError(f"camera '{camera}' is not in the store at '{self.root}'", f"set data.camera to one of {self.cameras}")
        return self._images(episode, camera, t)

    def frames(self, episode: int, camera: str | None = None) -> np.ndarray:
        """All images of one episode [T, H, W, 3] uint8."""
        return self._images(episode, camera or self.cameras[0], ())

    def _images(self, episode: int, camera: str, index) -> np.ndarray:
        shard, key = self._index[episode]
        try:
            handle = self._file(shard)  # first: in a new process this also empties the cache below
            images = self._image_sets.get((episode, camera))
            if images is None:  # a 4-level h5py path lookup costs about as much as reading a 128 px frame: once
                images = self._image_sets[episode, camera] = handle["data"][key]["obs"][camera]
            return images[index]
        except (KeyError, OSError) as err:  # h5py reports a missing or unreadable dataset as either
            raise VistaError(
                f"episode {key} of '{self.root / shard}' has no readable '{camera}' images ({err})",
                "the shard is damaged: delete it and write it again (vista-demos regenerates missing "
                "shards; an imported store is re-imported)",
            ) from None

    def key(self, episode: int) -> str:
        """A name for the episode that survives adding shards: '<shard stem>/<demo key>'."""
        shard, demo = self._index[episode]
        return f"{Path(shard).stem}/{demo}"

    def extra(self, episode: int, keys: tuple[str, ...] | None = None) -> dict[str, np.ndarray]:
        """Per-step arrays stored with the episode (all, or the named ones that exist)."""
        shard, key = self._index[episode]
        demo = self._file(shard)["data"][key]
        if "extra" not in demo:
            return {}
        names = demo["extra"].keys() if keys is None else [k for k in keys if k in demo["extra"]]
        return {k: demo["extra"][k][()] for k in names}

    def episode(self, episode: int) -> Episode:
        a = self.attrs(episode)
        shard, key = self._index[episode]
        demo = self._file(shard)["data"][key]
        extra = self.extra(episode)
        return Episode(
            images={c: demo["obs"][c][()] for c in self.cameras},
            actions=self.actions(episode),
            language=a["language"],
            task=a["task"],
            success=bool(a["success"]),
            source=a["source"],
            seed=int(a["seed"]),
            extra=extra,
        )

    def instructions(self) -> list[str]:
        return sorted({a["language"] for a in self._attrs})

    def coverage(self) -> dict[str, int]:
        """What statistics of this store must describe: shard name -> its number of episodes."""
        counts: dict[str, int] = {}
        for shard, _ in self._index:
            counts[shard] = counts.get(shard, 0) + 1
        return counts

    def compute_stats(self) -> ActionStats:
        if not self._actions:
            raise VistaError(f"the store at '{self.root}' has no episodes", "write episodes before training on it")
        stats = ActionStats.from_actions(np.concatenate(self._actions), len(self._actions))
        stats.shards = self.coverage()
        return stats

    def stats(self) -> ActionStats:
        """The saved statistics, when they describe the shards the store holds now; else computed and saved.

        A writer killed between adding a shard and rewriting stats.json (or a shard added by hand) would
        otherwise leave statistics of the old episodes, and training would normalise with them silently.
        Statistics that record no shards (stores written before they did) are checked by episode count."""
        path = self.root / "stats.json"
        if path.exists():
            saved = ActionStats.load(path)
            if saved.shards == self.coverage() or (saved.shards is None and saved.num_episodes == len(self)):
                return saved
            print(
                f"{path} describes {saved.num_episodes} episodes in {len(saved.shards or {}) or 'unrecorded'} shards, "
                f"the store holds {len(self)} in {len(self.coverage())}: recomputing it"
            )
        stats = self.compute_stats()
        try:
            stats.save(path)
        except OSError as err:  # a read-only store still trains, with the statistics computed here
            print(f"could not save {path} ({err}); using the statistics computed now")
        return stats

    def close(self) -> None:
        for f in self._handles.values():
            f.close()
        self._handles, self._image_sets = {}, {}

    def __getstate__(self):
        state = self.__dict__.copy()
        state["_handles"], state["_image_sets"] = {}, {}
        return state


def _py(v):
    if isinstance(v, bytes):
        return v.decode()
    if isinstance(v, np.generic):
        return v.item()
    return v


def create_store(root: str | os.PathLike, action_dim: int, cameras: list[str], **meta) -> Path:
    """Create (or re-open) a store folder; refuses to change the declared action_dim or cameras."""
    root = Path(root)
    meta_path = root / "meta.json"
    want = {"format": FORMAT, "version": VERSION, "action_dim": int(action_dim), "cameras": list(cameras), **meta}
    if meta_path.exists():
        have = read_json(meta_path)
        if not isinstance(have, dict) or have.get("format") != FORMAT:
            raise not_ours(root, "an episode store")
        if have.get("action_dim") != want["action_dim"] or have.get("cameras") != want["cameras"]:
            raise VistaError(
                f"the store at '{root}' declares action_dim={have.get('action_dim')} cameras={have.get('cameras')}, "
                f"not action_dim={action_dim} cameras={list(cameras)}",
                "write into a new folder, or match the existing declaration",
            )
        return root
    claim_folder(root, want, "an episode store")
    return root


def update_meta(root: str | os.PathLike, **meta) -> None:
    """Add keys to a store's meta.json (atomically)."""
    path = Path(root) / "meta.json"
    write_json(path, {**read_json(path), **meta})


def write_shard(root: str | os.PathLike, shard: str, episodes: Iterator[Episode] | list[Episode], compression: str | None = "lzf") -> Path:
    """Write episodes into <root>/<shard>.hdf5 atomically; return its path.

    Every episode is validated against the store's declaration before anything becomes visible.
    Images are chunked one frame per chunk so random access reads one frame.
    """
    root = Path(root)
    meta = read_json(root / "meta.json")
    action_dim, cameras = int(meta["action_dim"]), list(meta["cameras"])
    final = root / f"{shard}{SHARD_SUFFIX}"
    with atomic_path(final) as tmp, FailLateFile(tmp) as file, h5py.File(file, "w") as f:
        data = f.create_group("data")
        data.attrs["action_dim"] = action_dim
        n = 0
        for i, ep in enumerate(episodes):
            validate_episode(ep, action_dim, cameras)
            g = data.create_group(f"demo_{i}")
            g.create_dataset("actions", data=np.asarray(ep.actions, dtype=np.float32))
            obs = g.create_group("obs")
            for cam in cameras:
                img = ep.images[cam]
                obs.create_dataset(cam, data=img, chunks=(1, *img.shape[1:]), compression=compression)
            if ep.extra:
                ex = g.create_group("extra")
                for k, v in ep.extra.items():
                    v = np.asarray(v)
                    chunks = (1, *v.shape[1:]) if v.ndim >= 3 else None  # per-frame maps: one frame per chunk
                    ex.create_dataset(k, data=v, chunks=chunks, compression=compression if chunks else None)
            g.attrs.update(
                language=ep.language, task=ep.task, success=bool(ep.success), source=ep.source, seed=int(ep.seed), num_samples=len(ep)
            )
            n += 1
        data.attrs["total"] = n
    return final


def finalize_store(root: str | os.PathLike) -> ActionStats:
    """Recompute and save stats.json after shards were added."""
    store = EpisodeStore(root)
    stats = store.compute_stats()
    stats.save(Path(root) / "stats.json")
    store.close()
    return stats
