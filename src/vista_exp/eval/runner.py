"""Closed-loop evaluation of a policy in a simulator with receding horizon control (RHC).

The policy predicts a chunk of H actions; the first `execute_horizon` of them are executed
before the next query (H-H: the paper's "8-8", H-4: "8-4"). This module is the sequential runner: tasks
run in parallel processes, each with its own environment and its own copy of the policy (eval.num_envs=0).
eval/vector.py is the default, vectorised one, which gives the same episodes.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass

import numpy as np

from vista_exp.errors import VistaError
from vista_exp.workers import map_in_workers


@dataclass(frozen=True, kw_only=True)
class EvalJob:
    """One task's episodes under one protocol (evaluate.plan builds them; every field by name)."""

    policy: str
    env: str  # the simulator adapter's class path (eval.env)
    suite: str
    task: str
    seeds: tuple[int, ...]  # one reset seed per episode (Meta-World); LIBERO uses init-state indices
    init_states: bool  # reset from the suite's fixed initial states (index = seed)
    render_size: int
    execute_horizon: int
    max_steps: int  # the policy's step budget, counted after the wait (OpenVLA: the suite's limit)
    wait_steps: int
    wait_action: tuple[float, ...]
    gripper: str = "env"  # "env": actions as the data stored them; "openvla": OpenVLA's LIBERO post-processing
    blind: bool = False  # replace the image by a fixed blank frame (how much success comes from vision)
    video_dir: str | None = None  # where rollout videos go; None = none
    threads: int = 1  # torch threads of a per-process worker
    record_vc: bool = False  # visual conditioning [M] at every policy query (Figure 3's success/failure split)
    fast_render: bool = True  # no shadows / multisampling: as the training store's frames were rendered
    center_crop: bool = False  # OpenVLA's evaluation crop, for a policy trained with image augmentation
    env_seed: int | None = None  # seeds the simulator once per task (OpenVLA's LIBERO protocol: 0); None = per episode
    unnorm_key: str | None = None  # a released OpenVLA snapshot: which dataset statistics un-normalize its actions
    video_failures: bool = False  # also write a video of every failed episode (every frame of every episode is rendered)
    base_path: str | None = None  # where the released snapshot the policy was trained from is now (model.path)


@dataclass
class EpisodeResult:
    task: str
    seed: int
    success: bool
    steps: int
    policy_seconds: float
    sim_seconds: float
    blind: bool = False
    vc: list[list[float]] | None = None  # per policy query: VC per action token [M]
    actions: str | None = None  # action_digest of the executed actions


def openvla_gripper(action: np.ndarray) -> np.ndarray:
    """OpenVLA's LIBERO gripper: [0, 1] (1 = open) -> {-1 = open, +1 = close}."""
    a = action.copy()
    a[..., -1] = -np.sign(2 * a[..., -1] - 1)
    return a


def vc_generator(seed: int, query: int):
    """The generator of an episode's query-th VC measurement (the same however episodes are batched)."""
    import torch

    return torch.Generator().manual_seed(seed * 100_003 + query)


def action_digest(actions: list[np.ndarray]) -> str:
    """sha256 of the executed actions (float32): two runs executed the same actions iff their digests agree."""
    import hashlib

    return hashlib.sha256(np.asarray(actions, np.float32).tobytes()).hexdigest()[:16]


class RecedingHorizonPolicy:
    """Queries the policy for a chunk and replays its first `execute_horizon` actions."""

    def __init__(
        self,
        policy,
        instruction: str,
        execute_horizon: int,
        blank: np.ndarray | None = None,
        record_vc: bool = False,
        seed: int = 0,
        center_crop: bool = False,
    ):
        if not 1 <= execute_horizon <= policy.horizon:
            raise VistaError(
                f"eval.execute_horizon={execute_horizon} is outside 1..{policy.horizon} (the policy's chunk)",
                f"use a value from 1 to {policy.horizon} (the paper: {policy.horizon} or 4)",
            )
        self.policy, self.instruction, self.k, self.blank = policy, instruction, execute_horizon, blank
        self.record_vc, self.seed, self.center_crop = record_vc, seed, center_crop
        self.queue: list[np.ndarray] = []
        self.queries = 0
        self.vc: list[list[float]] = []

    def reset(self, seed: int = 0) -> None:
        self.queue, self.vc, self.seed = [], [], seed
        if hasattr(self.policy, "reset"):  # a stateful policy (the scripted expert) starts each episode afresh
            self.policy.reset()

    def view(self, image: np.ndarray) -> np.ndarray:
        """What the policy sees: with center_crop, OpenVLA's evaluation crop at the model's input size (resize
        first, then crop the central sqrt(0.9) of each side and resize back, as OpenVLA's eval script does)."""
        if not self.center_crop:
            return image
        from vista_exp.data.augment import center_crop, resize

        return center_crop(resize(image, self.policy.spec.image_size, self.policy.spec.resize))

    def __call__(self, obs: dict) -> np.ndarray:
        if not self.queue:
            image = self.view(obs["image"] if self.blank is None else self.blank)
            if self.record_vc:  # VC per action token at this observation, seeded per episode and query
                chunks, vc = self.policy.act_and_measure([image], [self.instruction], [0], [vc_generator(self.seed, len(self.vc))])
                self.vc.append(vc[0].tolist())
            else:
                chunks = self.policy.act([image], [self.instruction])
            chunk = chunks[0]
            self.queries += 1
            self.queue = list(chunk[: self.k])
        return self.queue.pop(0)


def rollout_episodes(env, policy, job: EvalJob) -> list[EpisodeResult]:
    """Run job.seeds episodes of `policy` (anything with .horizon and .act(images, instructions)) in `env`."""
    from vista_exp.eval.video import records_video, write_episode_videos

    blank = np.zeros((job.render_size, job.render_size, 3), np.uint8) if job.blind else None
    rhc = RecedingHorizonPolicy(
        policy, env.instruction, job.execute_horizon, blank, record_vc=job.record_vc and not job.blind, center_crop=job.center_crop
    )
    init = env.init_states() if job.init_states else None
    results = []
    for i, seed in enumerate(job.seeds):
        policy_s = sim_s = 0.0
        t0 = time.perf_counter()
        # a fixed initial state keeps the simulator's own random stream (seeded once, at creation, with env_seed)
        obs = env.reset(
            seed=None if init is not None and job.env_seed is not None else seed, init_state=None if init is None else init[seed]
        )
        for _ in range(job.wait_steps):  # let objects settle (OpenVLA's LIBERO protocol); not part of the budget
            obs, _, _, _ = env.step(np.asarray(job.wait_action))
        sim_s += time.perf_counter() - t0
        rhc.reset(seed)
        frames = [obs["image"]] if records_video(job, i == 0) else None
        success, steps, executed = False, 0, []
        while True:
            t0 = time.perf_counter()
            action = rhc(obs)
            if job.gripper == "openvla":
                action = openvla_gripper(action)
            executed.append(action)
            t1 = time.perf_counter()
            obs, success, done, _ = env.step(action)
            t2 = time.perf_counter()
            policy_s, sim_s, steps = policy_s + t1 - t0, sim_s + t2 - t1, steps + 1
            if frames is not None:
                frames.append(obs["image"])
            if done:
                break
        write_episode_videos(job, seed, i == 0, bool(success), frames)
        results.append(
            EpisodeResult(
                job.task,
                seed,
                bool(success),
                steps,
                policy_s,
                sim_s,
                job.blind,
                vc=list(rhc.vc) if rhc.record_vc else None,
                actions=action_digest(executed),
            )
        )
    return results


def env_options(job: EvalJob) -> dict:
    """make_env keywords for a job: the step limit counts the wait steps too, so the policy gets its whole
    budget after them (OpenVLA: `while t < max_steps + num_steps_wait`)."""
    options = {"max_steps": job.max_steps + job.wait_steps, "fast_render": job.fast_render}
    if job.env_seed is not None:
        options["seed"] = job.env_seed
    return options


def run_job(job: EvalJob) -> list[EpisodeResult]:
    """Worker: load the policy and an environment, run the job's episodes."""
    import torch

    from vista_exp.envs import make_env
    from vista_exp.models import load_policy

    torch.set_num_threads(job.threads)
    policy = load_policy(job.policy, unnorm_key=job.unnorm_key, base_path=job.base_path)
    env = make_env(job.env, job.suite, job.task, image_size=job.render_size, **env_options(job))
    try:
        return rollout_episodes(env, policy, job)
    finally:
        env.close()


def run_jobs(jobs: list[EvalJob], workers: int, progress: bool = True, skip=frozenset()):
    """Run evaluation jobs in `workers` spawned processes (GL contexts must not cross fork()), yielding each
    job's results as it finishes; a worker's error or death ends the evaluation at once (workers.map_in_workers).
    skip: (blind, task, seed) episodes already done."""
    import dataclasses

    from tqdm import tqdm

    jobs = [dataclasses.replace(j, seeds=tuple(s for s in j.seeds if (j.blind, j.task, s) not in skip)) for j in jobs]
    jobs = [j for j in jobs if j.seeds]
    total = sum(len(j.seeds) for j in jobs)
    video_dirs = sorted({j.video_dir for j in jobs if j.video_dir})
    with tqdm(total=total, desc="evaluation", unit="ep", disable=not progress) as bar:
        for rows in map_in_workers(run_job, jobs, workers, "evaluation job", video_dirs):
            yield from rows
            bar.update(len(rows))


def summarize(results: list[EpisodeResult]) -> dict:
    """Per-task and mean success with Wilson 95% intervals; wall time split into simulator and policy."""
    from vista_exp.eval.stats import wilson_interval

    per_task = {}
    for task in sorted({r.task for r in results}):
        rows = [r for r in results if r.task == task]
        s = sum(r.success for r in rows)
        per_task[task] = {
            "success_rate": s / len(rows),
            "successes": s,
            "episodes": len(rows),
            "ci95": list(wilson_interval(s, len(rows))),
            "mean_steps": float(np.mean([r.steps for r in rows])),
        }
    s, n = sum(r.success for r in results), len(results)
    policy_s, sim_s = sum(r.policy_seconds for r in results), sum(r.sim_seconds for r in results)
    return {
        "success_rate": s / max(n, 1),
        "successes": s,
        "episodes": n,
        "ci95": list(wilson_interval(s, n)),
        "task_mean_success_rate": float(np.mean([t["success_rate"] for t in per_task.values()])) if per_task else 0.0,
        "per_task": per_task,
        "policy_seconds": round(policy_s, 2),
        "sim_seconds": round(sim_s, 2),
        "episodes_detail": [asdict(r) for r in results],
    }


def markdown_table(summaries: dict[str, dict]) -> str:
    """Columns: one per evaluated variant (e.g. policy, blind baseline); rows: tasks + mean."""
    names = list(summaries)
    tasks = sorted({t for s in summaries.values() for t in s["per_task"]})
    head = "| task | " + " | ".join(names) + " |"
    lines = [head, "|---|" + "---:|" * len(names)]

    def cell(d):
        lo, hi = d["ci95"]
        return f"{100 * d['success_rate']:.0f}% [{100 * lo:.0f}, {100 * hi:.0f}] ({d['successes']}/{d['episodes']})"

    for t in tasks:
        lines.append(f"| {t} | " + " | ".join(cell(summaries[n]["per_task"][t]) for n in names) + " |")
    lines.append("| **mean** | " + " | ".join(cell(summaries[n]) for n in names) + " |")
    return "\n".join(lines)


class ExpertChunkPolicy:
    """A scripted expert behind the policy interface, to check the evaluation loop itself.

    The expert reads the simulator state, not the image; each chunk repeats its current action,
    so receding horizon control with a small execute_horizon still lets a P-controller succeed.
    """

    def __init__(self, env, horizon: int = 8):
        self.expert, self.horizon = env.expert(), horizon

    def reset(self) -> None:
        """A new episode: the expert plans afresh (RecedingHorizonPolicy.reset calls this)."""
        self.expert.reset()

    def act(self, images, instructions) -> np.ndarray:
        a = np.asarray(self.expert({}), np.float32)
        return np.repeat(a[None, None], self.horizon, axis=1).repeat(len(images), axis=0)
