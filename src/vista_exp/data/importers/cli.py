"""`vista-import FORMAT SRC OUT`: convert published demonstrations into an episode store.

FORMAT: libero-hdf5 (LIBERO's original files), rlds (OpenVLA's libero_*_no_noops TFRecords),
lerobot (LeRobot v2.x and v3.0, by the dataset's codebase_version: parquet + video), calvin (CALVIN's released splits, one episode per annotated window;
resumable). OUT must not exist yet: an import never touches an existing store.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from vista_exp.data.importers.common import GRIPPER_CONVENTIONS, write_import
from vista_exp.errors import VistaError, exit_on_user_error
from vista_exp.fileio import atomic_path
from vista_exp.outputs import Snapshot


def run(
    fmt: str,
    src: str,
    out: str,
    action_dim: int = 7,
    drop_noops: bool = True,
    gripper: str = "env",
    wrist: bool = False,
    image_key: str | None = None,
    shard_size: int = 50,
    replay=None,
) -> Path:
    """replay: a libero_hdf5.Replay to re-render and verify LIBERO's demonstrations in the simulator (OpenVLA's
    regenerated data); its per-task kept/dropped counts go into the store's meta.json and are printed."""
    if gripper not in GRIPPER_CONVENTIONS:
        raise VistaError(f"unknown gripper convention {gripper!r}", f"use one of {GRIPPER_CONVENTIONS}")
    out_path = Path(out)
    if out_path.exists():
        raise VistaError(f"'{out_path}' already exists", "import into a new folder; existing stores are never modified")
    if not Path(src).exists():
        raise VistaError(f"'{src}' does not exist", "pass the downloaded dataset's folder or file")
    if replay is not None and fmt != "libero-hdf5":
        raise VistaError(
            f"--replay needs LIBERO's original files (libero-hdf5), not {fmt}",
            "drop --replay: RLDS and LeRobot LIBERO data are already regenerated",
        )
    meta: dict = {"verified": False}  # success is the source's claim unless a replay checked it
    report = None
    if fmt == "libero-hdf5":
        from vista_exp.data.importers.libero_hdf5 import ReplayReport
        from vista_exp.data.importers.libero_hdf5 import read_libero_hdf5 as reader

        report = ReplayReport() if replay is not None else None
        episodes, source = reader(src, wrist=wrist, replay=replay, report=report), "libero_hdf5"
    elif fmt == "rlds":
        from vista_exp.data.importers.rlds import read_rlds

        episodes, source = read_rlds(src, action_dim=action_dim, wrist=wrist), "rlds"
    elif fmt == "lerobot":
        from vista_exp.data.importers.lerobot import read_lerobot

        episodes, source = read_lerobot(src, image_key=image_key), "lerobot"
    else:
        raise VistaError(f"unknown format {fmt!r}", "use libero-hdf5, rlds or lerobot")
    cameras = ["image", "wrist"] if wrist and fmt != "lerobot" else ["image"]
    # the whole store appears at once: a failed import leaves no partial store behind, nor the folders above it
    # that it had to create
    parents = Snapshot.take(out_path.parent)
    try:
        with atomic_path(out_path, is_dir=True) as tmp:
            if report is not None:
                meta = {"verified": True, "fast_render": False, "replay": {"image_size": replay.image_size}}
            write_import(tmp, episodes, action_dim, cameras, source, drop_noops, gripper, shard_size, **meta)
            if report is not None:
                from vista_exp.data.store import update_meta

                update_meta(tmp, replay={"image_size": replay.image_size, "tasks": report.tasks})
                print(report.table())
    except BaseException:
        parents.remove_new_ancestors(parents.root)
        raise
    return out_path


@exit_on_user_error
def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("format", choices=["libero-hdf5", "rlds", "lerobot", "calvin"])
    p.add_argument("src", help="downloaded dataset (folder or file)")
    p.add_argument("out", help="new episode store folder")
    p.add_argument("--action-dim", type=int, default=7, help="declared action dimension (LIBERO: 7)")
    p.add_argument("--keep-noops", action="store_true", help="keep no-op steps (dropped by OpenVLA's rule by default)")
    p.add_argument(
        "--gripper",
        default="env",
        choices=GRIPPER_CONVENTIONS,
        help="env: as recorded (-1 open, +1 close); openvla: [0, 1] with 1 = open, as OpenVLA trains",
    )
    p.add_argument("--wrist", action="store_true", help="also import the wrist camera")
    p.add_argument("--image-key", default=None, help="LeRobot: which image/video feature is the main camera")
    p.add_argument(
        "--replay",
        action="store_true",
        help="libero-hdf5: replay each demonstration in the simulator, re-render it and keep only successful "
        "replays (OpenVLA's regenerated LIBERO data)",
    )
    p.add_argument("--size", type=int, default=256, help="--replay: rendered image side in pixels (OpenVLA: 256)")
    p.add_argument("--suite", default=None, help="--replay: the LIBERO suite (default: found from each file's task name)")
    p.add_argument("--split", default="training", help="calvin: training or validation")
    p.add_argument("--max-frames", type=int, default=64, help="calvin: frames kept per annotated window (the paper: 64)")
    a = p.parse_args(argv)
    if a.format == "calvin":
        from vista_exp.data.importers.calvin import import_calvin

        out = import_calvin(a.src, a.out, split=a.split, max_frames=a.max_frames, wrist=a.wrist)
        _summary(out)
        return
    if a.size < 1:
        raise VistaError(f"--size {a.size} is not an image side", "use a positive number of pixels, e.g. 256")
    from vista_exp.data.importers.libero_hdf5 import Replay

    replay = Replay(a.size, a.suite) if a.replay else None
    _summary(run(a.format, a.src, a.out, a.action_dim, not a.keep_noops, a.gripper, a.wrist, a.image_key, replay=replay))


def _summary(out: Path) -> None:
    from vista_exp.data.store import EpisodeStore

    store = EpisodeStore(out)
    print(f"imported {len(store)} episodes ({store.num_frames} frames) into {out}")


if __name__ == "__main__":
    main()
