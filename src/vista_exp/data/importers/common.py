"""What every importer does after reading: optional no-op filtering, gripper convention, sharded writes."""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

import numpy as np

from vista_exp.data.store import Episode, create_store, finalize_store, update_meta, write_shard
from vista_exp.envs.rollout import noop_mask

GRIPPER_CONVENTIONS = ("env", "openvla")


def to_openvla_gripper(actions: np.ndarray) -> np.ndarray:
    """-1 open / +1 close -> OpenVLA's LIBERO convention: clip to [0, 1], then invert (1 = open)."""
    a = actions.copy()
    a[:, -1] = 1.0 - np.clip(a[:, -1], 0.0, 1.0)
    return a


def finish_episode(ep: Episode, drop_noops: bool, gripper: str) -> Episode:
    actions = np.asarray(ep.actions, np.float32)
    keep = ~noop_mask(actions) if drop_noops else np.ones(len(actions), bool)
    if gripper == "openvla":
        actions = to_openvla_gripper(actions)
    ep.images = {k: v[keep] for k, v in ep.images.items()}
    ep.extra = {k: np.asarray(v)[keep] for k, v in ep.extra.items()}
    ep.actions = actions[keep]
    return ep


def write_import(
    out: str | Path,
    episodes: Iterable[Episode],
    action_dim: int,
    cameras: list[str],
    source: str,
    drop_noops: bool,
    gripper: str,
    shard_size: int = 50,
    **meta,
) -> Path:
    """Write episodes into a new store at `out`, `shard_size` episodes per shard, then its statistics.

    The store records the frames' size and that they were rendered elsewhere (fast_render false: OpenVLA's
    and LIBERO's data are rendered with LIBERO's defaults, shadows and multisampling on), so evaluation
    renders the same way. meta: more keys for meta.json (an importer's `fast_render` overrides this one)."""
    meta = {"fast_render": False, **meta}
    root = create_store(out, action_dim=action_dim, cameras=cameras, source=source, gripper=gripper, **meta)
    batch, index, size = [], 0, None
    for ep in episodes:
        ep = finish_episode(ep, drop_noops, gripper)
        if len(ep) == 0:
            continue
        if size is None:
            size = int(ep.images[cameras[0]].shape[1])
            update_meta(root, image_size=size)
        batch.append(ep)
        if len(batch) == shard_size:
            write_shard(root, f"{source}_{index:05d}", batch)
            batch, index = [], index + 1
    if batch:
        write_shard(root, f"{source}_{index:05d}", batch)
    finalize_store(root)
    return Path(root)
