"""`vista-demos`: scripted-expert demonstrations -> episode store, in parallel, resumable.

Each (task, block) of `demos.block` episodes is one shard, written atomically when the block is
full; a re-run skips shards already on disk. Episodes start from fresh random resets seeded
with a recorded seed (never from a suite's fixed evaluation states) and only successes are kept.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from omegaconf import DictConfig, OmegaConf
from tqdm import tqdm

from vista_exp.cli import hydra_command
from vista_exp.data.store import (
    Episode,
    EpisodeStore,
    create_store,
    finalize_store,
    write_shard,
)
from vista_exp.envs.rollout import noop_mask, run_expert_episode
from vista_exp.errors import VistaError
from vista_exp.fileio import write_json
from vista_exp.outputs import Snapshot
from vista_exp.workers import map_in_workers

SEEDS_PER_TASK = 100_000
SEEDS_PER_BLOCK = 1_000


@dataclass(frozen=True)
class Block:
    env: str  # the simulator adapter's class path (data.env)
    suite: str
    task: str
    task_index: int
    block: int
    n_episodes: int
    render_size: int
    seed_start: int
    max_attempts: int
    drop_noops: bool
    root: str
    compression: str | None
    oracle: bool = False

    @property
    def shard(self) -> str:
        return f"{self.task}__{self.block:04d}"


def generate_block(job: Block) -> dict:
    """Worker: fill one shard with successful expert episodes; returns attempt/success counts."""
    from vista_exp.envs import make_env
    from vista_exp.envs.oracle import OracleRecorder

    env = make_env(job.env, job.suite, job.task, image_size=job.render_size)
    recorder = OracleRecorder(env) if job.oracle else None
    try:
        expert = env.expert()
        episodes, attempts, dropped = [], 0, 0
        while len(episodes) < job.n_episodes and attempts < job.max_attempts:
            seed = job.seed_start + attempts
            attempts += 1
            traj = run_expert_episode(env, expert, seed, recorder=recorder)
            if not traj.success:
                continue
            actions = np.stack(traj.actions).astype(np.float32)
            frames = np.stack(traj.frames["image"])
            keep = ~noop_mask(actions) if job.drop_noops else np.ones(len(actions), bool)
            dropped += int((~keep).sum())
            extra = {k: np.stack(v)[keep] for k, v in traj.extra.items()}
            episodes.append(
                Episode(
                    images={"image": frames[keep]},
                    actions=actions[keep],
                    language=env.instruction,
                    task=job.task,
                    success=True,
                    source="scripted",
                    seed=seed,
                    extra=extra,
                )
            )
        if episodes:
            write_shard(job.root, job.shard, episodes, compression=job.compression)
        return {
            "task": job.task,
            "block": job.block,
            "wanted": job.n_episodes,
            "attempts": attempts,
            "kept": len(episodes),
            "noops_dropped": dropped,
            "frames": int(sum(len(e) for e in episodes)),
        }
    finally:
        if recorder is not None:
            recorder.close()
        env.close()


def plan_blocks(cfg: DictConfig, root: Path) -> tuple[list[Block], list[str]]:
    from vista_exp.envs import resolve_tasks, task_names

    all_tasks = task_names(str(cfg.data.env), cfg.data.suite)
    tasks = resolve_tasks(str(cfg.data.env), cfg.data.suite, cfg.data.tasks)
    d = cfg.demos
    existing = {p.stem for p in root.glob("*.hdf5")}
    jobs, skipped = [], []
    for task in tasks:
        k = all_tasks.index(task)
        for b in range(-(-int(d.per_task) // int(d.block))):
            n = min(int(d.block), int(d.per_task) - b * int(d.block))
            job = Block(
                str(cfg.data.env),
                cfg.data.suite,
                task,
                k,
                b,
                n,
                int(cfg.data.render_size),
                int(d.seed_base) + SEEDS_PER_TASK * k + SEEDS_PER_BLOCK * b,
                min(SEEDS_PER_BLOCK, int(np.ceil(float(d.max_attempts) * n))),
                bool(d.drop_noops),
                str(root),
                None if d.compression in (None, "null") else str(d.compression),
                bool(d.get("oracle", False)),
            )
            if job.shard in existing:
                skipped.append(job.shard)
            else:
                jobs.append(job)
    return jobs, skipped


def report_table(rows: list[dict]) -> str:
    per_task: dict[str, list[int]] = {}
    for r in rows:
        a = per_task.setdefault(r["task"], [0, 0, 0])
        a[0] += r["kept"]
        a[1] += r["attempts"]
        a[2] += r["frames"]
    lines = ["| task | kept | attempts | expert success | frames |", "|---|---:|---:|---:|---:|"]
    for task, (kept, attempts, frames) in sorted(per_task.items()):
        lines.append(f"| {task} | {kept} | {attempts} | {100 * kept / max(attempts, 1):.0f}% | {frames} |")
    return "\n".join(lines)


def run(cfg: DictConfig) -> Path:
    if not cfg.data.get("suite") or not cfg.data.get("env"):
        raise VistaError(
            f"data={cfg.data.name} has no simulator (data.env, data.suite)", "use a simulator dataset, e.g. data=metaworld_mt10"
        )
    from vista_exp.envs import env_class

    action_dim = env_class(str(cfg.data.env)).action_dim
    if action_dim != int(cfg.data.action_dim):
        raise VistaError(
            f"{cfg.data.suite} has {action_dim}-dimensional actions but data.action_dim={cfg.data.action_dim}",
            f"set data.action_dim={action_dim}",
        )
    before = Snapshot.take(cfg.data.path)
    root = create_store(
        cfg.data.path,
        action_dim=action_dim,
        cameras=["image"],
        suite=cfg.data.suite,
        image_size=int(cfg.data.render_size),
        fast_render=True,
        gripper="env",
    )
    with before.undone_unless(lambda: bool(EpisodeStore.shard_paths(root))):  # finished shards stay: a re-run resumes
        jobs, skipped = plan_blocks(cfg, root)
        total = sum(j.n_episodes for j in jobs)
        print(f"{len(skipped)} shard(s) already written, {len(jobs)} to generate ({total} episodes) into {root}")
        rows = []
        with tqdm(total=total, desc="demonstrations", unit="ep", disable=not jobs) as bar:
            for row in map_in_workers(generate_block, jobs, int(cfg.demos.workers), "demonstration block", [root]):
                rows.append(row)
                bar.update(row["kept"])
    stats = finalize_store(root)
    table = report_table(rows)
    if rows:
        write_json(
            root / f"demos_report_{len(list(root.glob('demos_report_*.json')))}.json",
            {"config": OmegaConf.to_container(cfg.demos, resolve=True), "blocks": rows},
        )
        print(table)
    short = [r for r in rows if r["kept"] < r["wanted"]]
    store = EpisodeStore(root)
    print(f"store: {len(store)} episodes, {store.num_frames} frames, {stats.num_transitions} transitions")
    if short:
        print(f"warning: {len(short)} block(s) stopped short of their episode count (expert failures); see the table")
    return root


main = hydra_command("demos", run, "demos")


if __name__ == "__main__":
    main()
