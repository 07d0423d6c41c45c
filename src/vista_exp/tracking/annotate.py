"""`vista-annotate data=... tracker=lk`: track every episode of a store and keep n active tracks per frame.

Per episode: split into segments (paper appendix), track a 30x30 grid from each segment's first
frame, keep the points that pass the three filters over the segment, and for each frame t sample n of
the active tracks from t over the next L frames (from the segment whose first half holds t).
Episodes run in parallel worker processes; finished episodes are skipped on a re-run; every file is
written atomically. The summary counts frames without any active track (`tracks.on_empty` decides
whether training skips them or shows the plain image).
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass
from pathlib import Path

import cv2
import numpy as np
from omegaconf import DictConfig, OmegaConf
from tqdm import tqdm

from vista_exp.cli import hydra_command
from vista_exp.data.overlay import draw_tracks
from vista_exp.data.store import EpisodeStore
from vista_exp.envs.oracle import KEYS as ORACLE_KEYS
from vista_exp.errors import VistaError
from vista_exp.fileio import atomic_path, read_json, write_json
from vista_exp.outputs import Snapshot, claim_folder, not_ours
from vista_exp.tracking.backends import make_tracker
from vista_exp.tracking.filters import active_track_mask
from vista_exp.tracking.sampling import frame_tracks
from vista_exp.tracking.segments import grid_points, segment_for_frame, segments
from vista_exp.tracking.sim_oracle import require_oracle
from vista_exp.tracking.store import FORMAT, episode_file, write_episode_tracks
from vista_exp.workers import map_in_workers


@dataclass(frozen=True)
class TrackSettings:
    """Everything that determines an episode's tracks besides the tracker (pixels, frames)."""

    segment_length: int | None
    segment_stride: int
    max_whole_episode: int
    grid: int
    length: int
    n_tracks: int
    min_mean_disp: float
    min_moving_frac: float
    max_jump: float
    norm: str
    seed: int
    reference_size: int = 256  # px: the frame side min_mean_disp and max_jump are stated for

    def pixel_thresholds(self, width: int) -> tuple[float, float]:
        """(min_mean_disp, max_jump) in pixels of a frame `width` px wide: the paper's 2 px and 10 px hold at
        256 px, so a 128-px frame uses 1 px and 5 px (the same motion, measured at half the resolution)."""
        scale = width / self.reference_size
        return self.min_mean_disp * scale, self.max_jump * scale

    @classmethod
    def from_cfg(cls, tracks: DictConfig, horizon: int) -> TrackSettings:
        f = tracks.filters
        s = cls(
            None if tracks.segment_length is None else int(tracks.segment_length),
            int(tracks.segment_stride),
            int(tracks.max_whole_episode),
            int(tracks.grid),
            int(tracks.length or horizon),
            int(tracks.n_tracks),
            float(f.min_mean_disp),
            float(f.min_moving_frac),
            float(f.max_jump),
            str(f.norm),
            int(tracks.seed),
            int(f.reference_size),
        )
        if s.n_tracks > s.grid**2:
            raise VistaError(
                f"tracks.n_tracks={s.n_tracks} is larger than the {s.grid}x{s.grid} grid's N={s.grid**2} points",
                f"set tracks.n_tracks <= {s.grid**2} or a larger tracks.grid",
            )
        if s.segment_length is not None and not 0 < s.segment_stride <= s.segment_length:
            raise VistaError(
                f"tracks.segment_stride={s.segment_stride} must be in (0, segment_length={s.segment_length}]",
                "the paper's LIBERO setting is segment_length=32 segment_stride=16",
            )
        if s.reference_size < 1:
            raise VistaError(f"tracks.filters.reference_size={s.reference_size} must be a frame side in pixels", "use the paper's 256")
        if s.length < 1 or s.n_tracks < 1:
            raise VistaError(f"tracks.length={s.length} and tracks.n_tracks={s.n_tracks} must be >= 1", "use the paper's L=H and n=16")
        return s

    def check_episode(self, key: str, num_frames: int) -> None:
        if self.segment_length is not None and self.segment_length > num_frames:
            raise VistaError(
                f"tracks.segment_length={self.segment_length} is longer than episode {key} ({num_frames} frames)",
                f"use tracks.segment_length<={num_frames}, or tracks.segment_length=null to track whole episodes (CALVIN style)",
            )
        if self.segment_length is None and num_frames > self.max_whole_episode:
            raise VistaError(
                f"episode {key} has {num_frames} frames; whole-episode tracking is for at most tracks.max_whole_episode={self.max_whole_episode}",
                "use overlapping segments (tracks.segment_length=32 tracks.segment_stride=16) for long episodes",
            )


def annotate_frames(
    frames: np.ndarray, tracker, s: TrackSettings, rng: np.random.Generator, oracle: dict[str, np.ndarray] | None = None
) -> dict[str, np.ndarray]:
    """frames [T, H, W, 3] uint8 of one episode -> the per-frame track arrays of the track store."""
    T, H, W = frames.shape[:3]
    stride = s.segment_stride if s.segment_length is not None else T
    out = {
        "points": np.zeros((T, s.n_tracks, s.length, 2), np.float32),
        "visible": np.zeros((T, s.n_tracks, s.length), bool),
        "count": np.zeros(T, np.int16),
        "active": np.zeros(T, np.int16),
    }
    grid = grid_points(H, W, s.grid)
    min_disp, max_jump = s.pixel_thresholds(W)
    queries = np.concatenate([np.zeros((len(grid), 1), np.float32), grid], 1)
    for start, end in segments(T, s.segment_length, stride):
        served = [t for t in range(start, min(start + stride, T)) if segment_for_frame(t, T, s.segment_length, stride)[0] == start]
        if not served:
            continue
        seg_oracle = {k: v[start:end] for k, v in oracle.items()} if oracle else None
        tracks, visible = tracker(frames[start:end], queries, seg_oracle)
        active = active_track_mask(tracks, visible, min_disp, s.min_moving_frac, max_jump, s.norm)
        for t in served:
            pts, vis = frame_tracks(tracks, visible, active, start, t, s.length, s.n_tracks, rng)
            k, ell = pts.shape[:2]
            out["points"][t, :k, :ell], out["visible"][t, :k, :ell] = pts, vis
            out["count"][t] = k
            out["active"][t] = int((active & visible[:, t - start]).sum())
    return out


@dataclass(frozen=True)
class EpisodeJob:
    store: str
    episode: int
    key: str
    out: str
    camera: str | None
    tracker: dict
    settings: TrackSettings


def annotate_episode(job: EpisodeJob) -> dict:
    """Worker: track one episode and write its file; returns its per-frame counts."""
    store = EpisodeStore(job.store)
    tracker = make_tracker(OmegaConf.create(job.tracker))
    frames = store.frames(job.episode, job.camera)
    oracle = store.extra(job.episode, ORACLE_KEYS) if tracker.needs_oracle else None
    # one generator per episode, from its name: results do not depend on worker scheduling
    rng = np.random.default_rng([job.settings.seed, *job.key.encode()])
    arrays = annotate_frames(frames, tracker, job.settings, rng, oracle)
    write_episode_tracks(job.out, job.key, arrays)
    store.close()
    return {"key": job.key, "count": arrays["count"].tolist()}


def settings_record(cfg: DictConfig, settings: TrackSettings, store: EpisodeStore) -> dict:
    return {
        "format": FORMAT,
        "tracker": OmegaConf.to_container(cfg.tracker, resolve=True),
        "settings": asdict(settings),
        "camera": cfg.tracks.camera,
        "episode_store": str(store.root),
    }


def open_output(root: Path, record: dict) -> None:
    """Create the track store, or check that an existing one was made with the same settings."""
    meta = root / "meta.json"
    if meta.exists():
        have = read_json(meta)
        if not isinstance(have, dict) or have.get("format") != record.get("format"):
            raise not_ours(root, "a track store")
        changed = [k for k in ("tracker", "settings", "camera") if have.get(k) != record[k]]
        if changed:
            raise VistaError(
                f"the track store at '{root}' was made with different {', '.join(changed)}; resuming would mix them",
                "choose another tracks.path, or delete that folder to annotate from scratch",
            )
        return
    claim_folder(root, record, "a track store")


def write_histogram(path: Path, counts: np.ndarray, n: int) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 3))
    ax.bar(np.arange(n + 1), np.bincount(counts, minlength=n + 1)[: n + 1], color="tab:blue")
    ax.set_xlabel("sampled active tracks per frame")
    ax.set_ylabel("frames")
    ax.set_title(f"{len(counts)} frames, {100 * np.mean(counts == 0):.1f}% without tracks")
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=120)
    plt.close(fig)


def write_previews(root: Path, store: EpisodeStore, camera: str | None, n_previews: int, width: int, tip: float, seed: int) -> list[str]:
    """A few overlays of frames that have tracks, side by side with the plain frame."""
    from vista_exp.tracking.store import TrackStore

    tracks = TrackStore(root, store)
    candidates = [(e, t) for e in range(len(store)) for t in np.flatnonzero(tracks.count(e) > 0)]
    rng = np.random.default_rng(seed)
    picks = [candidates[i] for i in rng.choice(len(candidates), size=min(n_previews, len(candidates)), replace=False)]
    written = []
    for e, t in picks:
        image = store.frame(e, int(t), camera)
        pts, vis = tracks.tracks(e, int(t))
        panel = np.concatenate([image, draw_tracks(image, pts, vis, width, tip)], 1)
        path = root / "previews" / f"{store.key(e).replace('/', '__')}_t{int(t):04d}.png"
        path.parent.mkdir(exist_ok=True)
        ok, png = cv2.imencode(".png", cv2.cvtColor(panel, cv2.COLOR_RGB2BGR))
        with atomic_path(path) as tmp:
            tmp.write_bytes(png.tobytes())
        written.append(str(path))
    return written


def run(cfg: DictConfig) -> dict:
    from vista_exp.data.datamodule import open_store

    store = open_store(cfg.data)
    settings = TrackSettings.from_cfg(cfg.tracks, int(cfg.horizon))
    for e in range(len(store)):
        settings.check_episode(store.key(e), store.lengths[e])
    if cfg.tracks.camera is not None and cfg.tracks.camera not in store.cameras:
        raise VistaError(
            f"camera '{cfg.tracks.camera}' is not in the store at '{store.root}'", f"set tracks.camera to one of {store.cameras}"
        )
    tracker_cfg = OmegaConf.to_container(cfg.tracker, resolve=True)
    probe = make_tracker(cfg.tracker)  # fails here, once, if a backend's package or weights are missing
    if probe.needs_oracle:  # once here rather than in every worker
        require_oracle(store.extra(0, ORACLE_KEYS), f"'{store.root}'")
    root = Path(str(cfg.tracks.path))
    before = Snapshot.take(root)
    open_output(root, settings_record(cfg, settings, store))
    jobs = [
        EpisodeJob(str(store.root), e, store.key(e), str(root), cfg.tracks.camera, tracker_cfg, settings)
        for e in range(len(store))
        if not episode_file(root, store.key(e)).exists()
    ]
    print(f"{len(store) - len(jobs)} episode(s) already annotated, {len(jobs)} to track into {root}")
    start = time.monotonic()

    def annotated() -> bool:
        return any(episode_file(root, store.key(e)).exists() for e in range(len(store)))

    with before.undone_unless(annotated):  # finished episodes stay: a re-run resumes from them
        with tqdm(
            total=sum(store.lengths[j.episode] for j in jobs), desc=f"tracking ({cfg.tracker.name})", unit="frame", disable=not jobs
        ) as bar:
            for row in map_in_workers(annotate_episode, jobs, int(cfg.tracks.workers), "tracking job", [root]):
                bar.update(len(row["count"]))
    from vista_exp.tracking.store import TrackStore

    tracks = TrackStore(root, store)
    counts = np.concatenate([tracks.count(e) for e in range(len(store))]).astype(int)
    summary = {
        "tracker": cfg.tracker.name,
        "episodes": len(store),
        "frames": int(len(counts)),
        "frames_without_tracks": int((counts == 0).sum()),
        "share_without_tracks": float(np.mean(counts == 0)),
        "mean_tracks_per_frame": float(counts.mean()),
        "histogram": np.bincount(counts, minlength=settings.n_tracks + 1).tolist(),
        "on_empty": cfg.tracks.on_empty,
        # tracking time of the run that finished the store (a resumed one's earlier episodes are not in it)
        "seconds": round(time.monotonic() - start, 1),
    }
    write_json(root / "summary.json", summary)
    write_histogram(root / "histogram.png", counts, settings.n_tracks)
    summary["previews"] = write_previews(
        root, store, cfg.tracks.camera, int(cfg.tracks.previews), int(cfg.tracks.line_width), float(cfg.tracks.arrow_tip), settings.seed
    )
    print(
        f"{summary['frames']} frames: {summary['mean_tracks_per_frame']:.1f} tracks per frame on average, "
        f"{summary['frames_without_tracks']} ({100 * summary['share_without_tracks']:.1f}%) without any active track "
        f"(tracks.on_empty={cfg.tracks.on_empty}); summary, histogram and previews in {root}"
    )
    return summary


main = hydra_command("annotate", run, "annotate")


if __name__ == "__main__":
    main()
