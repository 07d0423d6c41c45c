"""Track annotation: frames/s end to end (tracking a 30x30 grid, filters, sampling, writing) at 128 and
256 px with 1 and 2 worker processes, and LK's median pixel error against the simulator oracle on the
moving points of real Meta-World and LIBERO demonstrations.
Usage: MUJOCO_GL=egl python benchmarks/annotation.py
"""

from __future__ import annotations

import os
import shutil
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
from common import OUT, ROOT, machine, write_section  # noqa: E402

SUITES = {
    "metaworld_mt10": ("[drawer-close-v3,window-open-v3]", 4),
    "libero_spatial": ("[pick_up_the_black_bowl_from_table_center_and_place_it_on_the_plate]", 4),
}


def compose(name: str, *overrides: str):
    from hydra import compose as hcompose
    from hydra import initialize_config_dir

    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        return hcompose(config_name=name, overrides=list(overrides))


def demo_store(suite: str, size: int):
    from vista_exp.demos import run

    tasks, per_task = SUITES[suite]
    path = OUT / f"annot_{suite}_{size}_{per_task}"
    if not (path / "stats.json").exists():
        run(
            compose(
                "demos",
                f"data={suite}",
                f"data.path={path}",
                f"data.render_size={size}",
                f"data.tasks={tasks}",
                f"demos.per_task={per_task}",
                "demos.block=1",
                "demos.oracle=true",
            )
        )
    return path


def annotate_rate(suite: str, path, workers: int, tracker: str = "lk") -> tuple[float, int]:
    from vista_exp.tracking.annotate import run

    out = path / "tracks" / f"bench_{tracker}_{workers}"
    shutil.rmtree(out, ignore_errors=True)
    start = time.perf_counter()
    summary = run(
        compose(
            "annotate",
            f"data={suite}",
            f"data.path={path}",
            f"tracker={tracker}",
            f"tracks.path={out}",
            f"tracks.workers={workers}",
            "tracks.previews=0",
        )
    )
    return summary["frames"] / (time.perf_counter() - start), summary["frames"]


def core_rate(path) -> float:
    """Frames/s of one process doing the per-episode work only (read, track, filter, sample, write)."""
    import tempfile

    from vista_exp.data.store import EpisodeStore
    from vista_exp.tracking.annotate import TrackSettings, annotate_frames
    from vista_exp.tracking.backends import make_tracker
    from vista_exp.tracking.store import write_episode_tracks

    cfg = compose("annotate", f"data.path={path}")
    settings, tracker = TrackSettings.from_cfg(cfg.tracks, 8), make_tracker(cfg.tracker)
    store = EpisodeStore(path)
    with tempfile.TemporaryDirectory() as out:
        start = time.perf_counter()
        for e in range(len(store)):
            arrays = annotate_frames(store.frames(e), tracker, settings, np.random.default_rng(e))
            write_episode_tracks(out, store.key(e), arrays)
        return store.num_frames / (time.perf_counter() - start)


def lk_error(path) -> tuple[float, float, int]:
    """Median / 90th-percentile LK error (px) on points the oracle sees moving, over every 32-frame segment."""
    from vista_exp.data.store import EpisodeStore
    from vista_exp.envs.oracle import KEYS
    from vista_exp.tracking.lk import LKTracker
    from vista_exp.tracking.segments import grid_points, segments
    from vista_exp.tracking.sim_oracle import SimOracleTracker

    store = EpisodeStore(path)
    errors = []
    for e in range(len(store)):
        frames, oracle = store.frames(e), store.extra(e, KEYS)
        g = grid_points(*frames.shape[1:3])
        q = np.concatenate([np.zeros((len(g), 1), np.float32), g], 1)
        for s, t in segments(len(frames)):
            if t - s < 8:
                continue
            truth, tv = SimOracleTracker()(frames[s:t], q, {k: v[s:t] for k, v in oracle.items()})
            lk, lv = LKTracker()(frames[s:t], q)
            moving = np.abs(np.diff(truth, axis=1)).sum(-1).mean(1) > 0.3 * frames.shape[1] / 128
            both = tv & lv & moving[:, None]
            both[:, 0] = False
            errors.append(np.linalg.norm(lk - truth, axis=-1)[both])
    err = np.concatenate(errors)
    return float(np.median(err)), float(np.percentile(err, 90)), int(err.size)


def main() -> None:
    speed = [
        "| suite | px | frames | per-episode work, 1 process (frames/s) | vista-annotate, 1 worker | 2 workers | 2 vs 1 | sim_oracle, 2 workers |",
        "|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    accuracy = ["| suite | px | LK median error (px) | 90th percentile (px) | point-frames |", "|---|---:|---:|---:|---:|"]
    for suite in SUITES:
        for size in (128, 256):
            path = demo_store(suite, size)
            core = core_rate(path)
            one, frames = annotate_rate(suite, path, 1)
            two, _ = annotate_rate(suite, path, 2)
            oracle, _ = annotate_rate(suite, path, 2, "sim_oracle")
            speed.append(f"| {suite} | {size} | {frames} | {core:.1f} | {one:.1f} | {two:.1f} | {two / one:.2f}x | {oracle:.1f} |")
            med, p90, n = lk_error(path)
            accuracy.append(f"| {suite} | {size} | {med:.2f} | {p90:.2f} | {n} |")
    text = (
        "## Track annotation (`MUJOCO_GL=egl python benchmarks/annotation.py`)\n\n"
        f"{machine()}. N = 900 grid points, 32-frame segments every 16 frames, n = 16, L = 8; "
        "LK = OpenCV pyramidal Lucas-Kanade with a forward-backward check.\n\n"
        "Frames/s. The command's figures include its fixed costs (worker start-up, the summary, the histogram), "
        "which dominate on a few episodes:\n\n"
        + "\n".join(speed)
        + "\n\nLK against the simulator oracle, on points the oracle sees moving (query frames excluded):\n\n"
        + "\n".join(accuracy)
        + "\n"
    )
    write_section("annotation", text)


if __name__ == "__main__":
    main()
