"""Small generated episodes for tests and the offline demo only; never a benchmark.

Each episode shows a dot and two coloured targets; the instruction names one target and the
actions steer the dot to it (dims 0-1: velocity, last dim: gripper closes on arrival, the rest:
small noise). So the actions depend on both the image and the language, which makes the data
learnable and lets a test tell a model that looks from one that does not.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

from vista_exp.data.store import Episode, create_store, finalize_store, write_shard
from vista_exp.errors import exit_on_user_error

COLOURS = {"red": (220, 40, 40), "blue": (40, 60, 220)}
CAMERA = "image"


def synthetic_episode(rng: np.random.Generator, image_size: int, action_dim: int, min_len: int, max_len: int) -> Episode:
    size = image_size
    targets = {name: rng.uniform(0.15, 0.85, size=2) for name in COLOURS}
    goal_name = str(rng.choice(list(COLOURS)))
    pos = rng.uniform(0.1, 0.9, size=2)
    T = int(rng.integers(min_len, max_len + 1))
    images = np.empty((T, size, size, 3), np.uint8)
    actions = np.zeros((T, action_dim), np.float32)
    radius = max(2, size // 24)
    for t in range(T):
        img = np.full((size, size, 3), 235, np.uint8)
        for name, xy in targets.items():
            c = (xy * size).astype(int)
            cv2.rectangle(img, tuple(c - radius), tuple(c + radius), COLOURS[name], -1)
        cv2.circle(img, tuple((pos * size).astype(int)), radius, (20, 20, 20), -1)
        images[t] = img
        delta = targets[goal_name] - pos
        vel = np.clip(delta / 0.1, -1.0, 1.0) * 0.8
        actions[t, :2] = vel
        if action_dim > 3:
            actions[t, 2:-1] = rng.normal(0, 0.05, size=action_dim - 3)
        actions[t, -1] = 1.0 if np.linalg.norm(delta) < 0.05 else 0.0
        pos = np.clip(pos + vel * 0.04, 0.0, 1.0)
    return Episode(
        images={CAMERA: images},
        actions=actions,
        language=f"move the dot to the {goal_name} square",
        task=f"reach_{goal_name}",
        success=True,
        source="synthetic",
        seed=-1,
    )


def write_synthetic_store(
    root: str | Path, n_episodes: int = 8, image_size: int = 64, action_dim: int = 7, min_len: int = 12, max_len: int = 24, seed: int = 0
) -> Path:
    """Write a complete store of `n_episodes` generated episodes into `root` (one shard)."""
    rng = np.random.default_rng(seed)
    root = create_store(root, action_dim=action_dim, cameras=[CAMERA], source="synthetic", image_size=image_size)
    episodes = []
    for i in tqdm(range(n_episodes), desc="synthetic episodes", disable=n_episodes < 50):
        ep = synthetic_episode(rng, image_size, action_dim, min_len, max_len)
        ep.seed = seed * 100_003 + i
        episodes.append(ep)
    write_shard(root, "synthetic", episodes)
    finalize_store(root)
    return Path(root)


@exit_on_user_error
def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description="Write a small generated episode store (tests and the offline demo only).")
    p.add_argument("out", help="store folder to write")
    p.add_argument("--episodes", type=int, default=32)
    p.add_argument("--image-size", type=int, default=64)
    p.add_argument("--action-dim", type=int, default=7)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--force", action="store_true", help="rewrite even if the store exists")
    args = p.parse_args(argv)
    out = Path(args.out)
    if (out / "stats.json").exists() and not args.force:
        print(f"{out} exists; keeping it (use --force to rewrite)")
        return
    write_synthetic_store(out, args.episodes, args.image_size, args.action_dim, seed=args.seed)
    print(f"wrote {args.episodes} synthetic episodes to {out}")


if __name__ == "__main__":
    main()
