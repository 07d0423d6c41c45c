"""The evaluation runner: EvalJobs' episodes played in simulator slots by one batched policy in this process.

The simulators run in gymnasium's vector envs: AsyncVectorEnv subprocesses for `eval.num_envs` > 1,
SyncVectorEnv in this process for 1 (or 0), the way OpenVLA's evaluation script plays them. The slots
(eval/gym_env.py) play the jobs' episodes: a slot whose episode ends takes the next seed of its task (any
variant of it, where episodes are independent), and when the task has none left, the next task (in a fresh
simulator). Each slot's episode has its own receding horizon control (eval/protocol.py). At every step, the
slots due for a query are served together: one batched `policy.act` (KV-cache decoding over the batch for the
discrete head, one pass for OFT), and, with visual conditioning recorded, the visual conditioning of those
slots measured in the same call (its sampled prefixes decoded in the same loop), whose random draws come from
each episode's own generators, so every number an episode produces is the one it would produce alone (tests
check them against recorded episodes).
Each finished episode is handed to `on_result` at once (the evaluation appends it to its episodes file).
A simulator renders only the frames that are looked at: the one before each policy query (every
execute_horizon steps) and, in an episode whose video is written, every frame. Rendering is most of a
simulator step's cost, and the skipped frames change nothing (physics and success do not depend on them).
"""

from __future__ import annotations

import functools
import time
from collections import deque
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field

import numpy as np

from vista_exp.errors import VistaError
from vista_exp.eval.expert import ScriptedExpert
from vista_exp.eval.protocol import (
    EvalJob,
    RecedingHorizon,
    blank_frame,
    check_execute_horizon,
    env_options,
    openvla_gripper,
    policy_view,
    vc_generator,
)
from vista_exp.eval.results import EpisodeResult, action_digest
from vista_exp.eval.video import records_video


@dataclass
class Slot:
    """What one slot is playing: the episode, its receding horizon control and what it has recorded so far."""

    job: EvalJob
    seed: int
    first: bool  # the first episode of its (task, variant): its video is written
    control: RecedingHorizon
    instruction: str = ""
    image: np.ndarray | None = None
    steps: int = 0
    policy_seconds: float = 0.0
    sim_seconds: float = 0.0
    executed: list[np.ndarray] = field(default_factory=list)
    vc: list[list[float]] = field(default_factory=list)
    frames: list[np.ndarray] | None = None


def make_vector_env(job: EvalJob, num_envs: int, start_method: str | None = None):
    """num_envs EvalSlotEnv simulators for job's suite and protocol: each in its own subprocess, or one in this
    process (num_envs 1). start_method: None = simulator_context's forkserver; "spawn" starts each in a fresh
    interpreter (benchmarks/slot_startup.py)."""
    import gymnasium as gym

    from vista_exp.eval.gym_env import EvalSlotEnv

    if num_envs <= 1:
        from vista_exp.envs.base import ensure_gl_backend

        ensure_gl_backend()  # before this process's first simulator import: mujoco reads MUJOCO_GL once
        slot = functools.partial(EvalSlotEnv, 0, *slot_arguments(job), in_subprocess=False)
        return gym.vector.SyncVectorEnv([slot], autoreset_mode=gym.vector.AutoresetMode.DISABLED)
    make = [functools.partial(EvalSlotEnv, i, *slot_arguments(job)) for i in range(num_envs)]
    from vista_exp.workers import main_module_hidden

    # forkserver: no GL context or h5py handle crosses a fork (the server only imports), and each slot forks from
    # a server that has imported the simulator once, instead of importing it again in a fresh interpreter as
    # spawn does (Meta-World: 1.35 CPU-s per slot spawned, 0.67 forked); without re-importing the command's __main__
    with main_module_hidden():
        return gym.vector.AsyncVectorEnv(
            make, context=start_method or simulator_context(job.env), autoreset_mode=gym.vector.AutoresetMode.DISABLED, daemon=True
        )


def slot_arguments(job: EvalJob) -> tuple:
    """EvalSlotEnv's arguments after the slot number: the simulator and the protocol's reset and wait."""
    return (job.env, job.suite, job.render_size, env_options(job), job.init_states, job.env_seed, job.wait_steps, tuple(job.wait_action))


def simulator_context(env: str) -> str:
    """The multiprocessing start method for simulator slots: a forkserver preloading the adapter's simulator
    modules (the rendering backend is fixed first: the server's mujoco import reads MUJOCO_GL). The preload list
    takes effect when the server starts, at the first evaluation of the process; later ones fork from it."""
    import multiprocessing as mp

    from vista_exp.envs import env_class
    from vista_exp.envs.base import ensure_gl_backend

    ensure_gl_backend()
    mp.set_forkserver_preload(["numpy", "gymnasium", "vista_exp.eval.gym_env", *env_class(env).simulator_modules])
    return "forkserver"


def simulator_died(vec, suite: str) -> VistaError:
    """The error for a vector env whose simulator subprocess died (its pipe closed mid-call): which one and how.
    Finished episodes are in the episodes file already, so the fix says a re-run resumes."""
    from vista_exp.workers import abnormal_exits, exit_description

    deaths = abnormal_exits(list(vec.processes))
    how = ", ".join(f"slot {i}: {exit_description(code)}" for i, code in deaths) or "its exit status is unknown"
    oom = any(code == -9 for _, code in deaths)
    return VistaError(
        f"a {suite} simulator process died during evaluation ({how})",
        ("killed with SIGKILL, most likely by the kernel's out-of-memory killer: " if oom else "")
        + "run fewer simulators at once (e.g. eval.num_envs=4; a LIBERO simulator takes about 2 GiB) and re-run: "
        "finished episodes are kept and the evaluation resumes after them",
    )


def check_jobs(jobs: list[EvalJob]) -> None:
    keys = {
        (
            j.policy,
            j.env,
            j.suite,
            j.render_size,
            j.execute_horizon,
            j.max_steps,
            j.wait_steps,
            j.init_states,
            j.env_seed,
            j.fast_render,
            j.gripper,
        )
        for j in jobs
    }
    if len(keys) != 1:
        raise ValueError("one vectorised evaluation runs one policy under one protocol; these jobs differ")


class VectorRunner:
    """Runs EvalJobs' episodes over `num_envs` simulator slots with one batched policy.

    policy: a VLA (anything with .horizon, .act(images, instructions) -> [B, H, D]) or the ScriptedExpert."""

    def __init__(self, policy, jobs: list[EvalJob], num_envs: int, batch_size: int | None = None, render_every_step: bool = False):
        """render_every_step: render frames nobody looks at too (only to measure what skipping them saves)."""
        check_jobs(jobs)
        self.render_every_step = bool(render_every_step)
        self.policy, self.jobs = policy, jobs
        self.num_envs = max(1, min(int(num_envs), sum(len(j.seeds) for j in jobs)))  # 0 plays as 1
        self.batch_size = int(batch_size or self.num_envs)
        job = jobs[0]
        check_execute_horizon(job.execute_horizon, policy.horizon)  # before any simulator starts
        self.expert = isinstance(policy, ScriptedExpert)
        from vista_exp.envs import env_class

        self.independent = env_class(job.env).episodes_independent

    def queues(self, done: set[tuple[bool, str, int]] = frozenset()) -> deque:
        """One queue of pending seeds per job (variant, task), in a fixed order; `done` (blind, task, seed) skipped.
        Where episodes depend on what their simulator played before (LIBERO: MuJoCo's warm start, the stream
        seeded once per task), a slot plays one job's episodes in order in one simulator, which keeps every
        episode identical to one played alone; there are then at most as many busy slots as tasks.
        Where they do not (Meta-World: every reset seeded), each episode is an entry of its own, for any slot,
        and the entries take the jobs in turn (the first episode of every job, then the second, ...), so that the
        first slots spread over the tasks and each can go on with its own task (`take`)."""
        order, entries = deque(), []
        for job in sorted(self.jobs, key=lambda j: (j.blind, j.task)):
            seeds = [(seed, i == 0) for i, seed in enumerate(job.seeds) if (job.blind, job.task, seed) not in done]
            if self.independent:  # any slot may play any episode: one queue entry each
                entries.extend((k, (job, deque([s]))) for k, s in enumerate(seeds))
            elif seeds:
                order.append((job, deque(seeds)))
        order.extend(entry for _, entry in sorted(entries, key=lambda e: e[0]))  # stable: jobs keep their order
        return order

    def take(self, previous: Slot | None, pending: deque) -> tuple[EvalJob, deque]:
        """The next pending entry for a slot that last played `previous`: where episodes are independent, the first
        one of the same task (blind or not), which plays in the simulator the slot already has; else the next.
        Building a simulator costs about 1.2 CPU-s on Meta-World (its model and its GL context), more than a
        100-step episode's steps."""
        if self.independent and previous is not None:
            for k, (job, _) in enumerate(pending):
                if job.task == previous.job.task:
                    entry = pending[k]
                    del pending[k]
                    return entry
        return pending.popleft()

    def run(
        self,
        on_result: Callable[[EpisodeResult], None],
        done: Iterable[tuple[bool, str, int]] = (),
        progress: Callable[[EpisodeResult], None] | None = None,
    ) -> None:
        pending = self.queues(set(done))
        if not pending:
            return
        from vista_exp.workers import sigterm_interrupts

        vec = make_vector_env(self.jobs[0], min(self.num_envs, len(pending)))
        try:
            with sigterm_interrupts():  # a stop (SIGTERM) unwinds to the close below, which ends the simulators quietly
                self._loop(vec, pending, on_result, progress)
        except (EOFError, BrokenPipeError, ConnectionResetError):
            if not hasattr(vec, "processes"):  # one simulator in this process: not a dead subprocess
                raise
            raise simulator_died(vec, self.jobs[0].suite) from None
        finally:
            vec.close(terminate=True)

    def _begin(self, vec, slots: list[Slot | None], free: list[int], pending: deque) -> None:
        """Give each free slot the next seed of its job, or, when its job is done, the next job (a fresh simulator)."""
        assignments = [None] * vec.num_envs
        for i in free:
            previous = slots[i]
            seeds = self.owned.get(i)
            if seeds:
                job, fresh = previous.job, False
            else:
                if not pending:
                    slots[i] = None
                    self.owned.pop(i, None)
                    continue
                job, seeds = self.take(previous, pending)
                self.owned[i] = seeds
                # a new job starts in a new simulator, unless its episodes are independent and the slot has its task
                # (every variant of a task runs under one protocol: check_jobs)
                fresh = not (self.independent and previous is not None and previous.job.task == job.task)
            seed, first = seeds.popleft()
            slots[i] = Slot(job, seed, first, RecedingHorizon(job.execute_horizon, self.policy.horizon))
            assignments[i] = (job.task, seed, fresh)
        starting = np.array([a is not None for a in assignments])
        if not starting.any():
            return
        # the vector env's own reset of these slots first: with autoreset off, gymnasium requires one after an
        # episode ended before the slot steps again (the slot's reset only marks it idle; `begin` starts the episode)
        vec.reset(options={"reset_mask": starting})
        for i, started in enumerate(vec.call("begin", assignments)):
            if isinstance(started, tuple) and started and started[0] == "error":
                raise VistaError(started[1], started[2])
            if started is not None:
                obs, instruction, seconds = started
                slot = slots[i]
                slot.image, slot.instruction, slot.sim_seconds = obs["image"], instruction, seconds
                slot.frames = [obs["image"]] if records_video(slot.job, slot.first) else None

    def _serve(self, vec, slots: list[Slot | None], need: list[int]) -> None:
        """Fill the queues of the slots in `need` with one batched policy call (and one batched VC measurement)."""
        start = time.perf_counter()
        if self.expert:
            chunks = dict(zip(need, [c for c in vec.call("expert_chunk", [i in need for i in range(vec.num_envs)]) if c is not None]))
        else:
            chunks = {}
            for at in range(0, len(need), self.batch_size):
                part = need[at : at + self.batch_size]
                images = [self.view(slots[i]) for i in part]
                instructions = [slots[i].instruction for i in part]
                measured = [k for k, i in enumerate(part) if slots[i].job.record_vc and not slots[i].job.blind]
                if measured:  # the VC prefixes decode in the chunks' loop, each from its episode's own generator
                    generators = [vc_generator(slots[part[k]].seed, len(slots[part[k]].vc)) for k in measured]
                    out, vc = self.policy.act_and_measure(images, instructions, measured, generators)
                    for k, values in zip(measured, vc):
                        slots[part[k]].vc.append(values.tolist())
                else:
                    out = self.policy.act(images, instructions)
                chunks.update(zip(part, out))
        share = (time.perf_counter() - start) / len(need)
        for i in need:
            slots[i].control.load(chunks[i])
            slots[i].policy_seconds += share

    def looks(self, slot: Slot) -> bool:
        """Whether the policy looks at this slot's frames (the blind variant and the expert do not)."""
        return not self.expert and not slot.job.blind

    def view(self, slot: Slot) -> np.ndarray:
        if slot.job.blind:
            return blank_frame(slot.job.render_size)
        return policy_view(slot.image, self.policy, slot.job.center_crop, slot.job.image_pipeline)

    def _loop(self, vec, pending: deque, on_result, progress) -> None:
        from vista_exp.eval.video import write_episode_videos

        vec.reset()
        self.owned: dict[int, deque] = {}  # slot -> the seeds of its job still to play
        slots: list[Slot | None] = [None] * vec.num_envs
        self._begin(vec, slots, list(range(vec.num_envs)), pending)
        dim = vec.single_action_space.shape[0]
        period = self.jobs[0].execute_horizon
        clock, waiting = 0, []  # vector steps taken; slots whose episode ended, waiting to start the next one
        while any(s is not None for s in slots):
            active = [i for i, s in enumerate(slots) if s is not None and i not in waiting]
            # a slot starts its next episode on the common query phase (every `period` steps): every slot then
            # queries on the same steps and the policy serves full batches. Started at once, an episode that
            # ended early would put its slot out of phase for good, and batches would shrink to one or two.
            # Waiting costs nothing (an idle slot is not stepped) and changes no episode.
            if waiting and (clock % period == 0 or not active):
                if not active:  # no slot is playing: the phase starts again with these
                    clock = 0
                starting, waiting = waiting, []
                self._begin(vec, slots, starting, pending)
                continue
            clock += 1
            need = [i for i in active if slots[i].control.due]
            if need:
                self._serve(vec, slots, need)
            actions = np.zeros((vec.num_envs, dim))  # [N, action_dim + 1]: the action, then the observe flag
            for i in active:
                slot = slots[i]
                action = slot.control.pop()
                if slot.job.gripper == "openvla":
                    action = openvla_gripper(action)
                slot.executed.append(action)
                actions[i, :-1] = action
                actions[i, -1] = self.render_every_step or slot.frames is not None or (slot.control.due and self.looks(slot))
            obs, _, terminated, _, info = vec.step(actions)
            finished = []
            for i in active:
                slot = slots[i]
                slot.steps += 1
                slot.sim_seconds += float(info["sim_seconds"][i])
                if info["observed"][i]:
                    slot.image = obs["image"][i].copy()  # the vector env's shared buffer is overwritten by the next step
                else:
                    slot.image = None  # never read: the next query's step is always observed
                if slot.frames is not None:
                    slot.frames.append(slot.image)
                if terminated[i]:
                    if "error" in info and info["_error"][i]:
                        raise VistaError(*str(info["error"][i]).split("\x00", 1))
                    job = slot.job
                    result = EpisodeResult(
                        job.task,
                        slot.seed,
                        bool(info["success"][i]),
                        slot.steps,
                        slot.policy_seconds,
                        slot.sim_seconds,
                        job.blind,
                        vc=list(slot.vc) if job.record_vc and not job.blind else None,
                        actions=action_digest(slot.executed),
                    )
                    write_episode_videos(job, slot.seed, slot.first, result.success, slot.frames)
                    on_result(result)
                    if progress is not None:
                        progress(result)
                    finished.append(i)
            waiting.extend(finished)
