"""The evaluation runner: the same episodes in one simulator in this process and in subprocess slots with a
batched policy (scripted expert and trained smoke policies, discrete and OFT, Meta-World and LIBERO; the
recorded episodes are in test_recorded_episodes.py), failure videos, a simulator that dies. The commands
around it (resume after a kill, shards, reuse by vista-run) are in test_eval_cli.py."""

from __future__ import annotations

import dataclasses
import os
import time

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")


MW = ["reach-v3", "drawer-close-v3"]
COMPARED = ("task", "seed", "blind", "success", "steps", "actions", "vc")


def job(suite: str, task: str, seeds, policy="expert", **kw):
    from vista_exp.envs import LIBERO, METAWORLD
    from vista_exp.eval.protocol import EvalJob

    libero = suite.startswith("libero")
    defaults = dict(
        policy=policy,
        env=LIBERO if libero else METAWORLD,
        suite=suite,
        task=task,
        seeds=tuple(seeds),
        init_states=libero,
        render_size=32,
        execute_horizon=4,
        max_steps=40 if libero else 120,
        wait_steps=10 if libero else 0,
        wait_action=(0, 0, 0, 0, 0, 0, -1.0) if libero else (0.0, 0.0, 0.0, -1.0),
        env_seed=0 if libero else None,
    )
    defaults.update(kw)
    return EvalJob(**defaults)


def played(jobs, policy="expert", num_envs=2):
    """The runner's episodes: num_envs 1 plays in this process (SyncVectorEnv), more in subprocesses."""
    from vista_exp.eval.expert import ScriptedExpert
    from vista_exp.eval.runner import VectorRunner

    out = []
    VectorRunner(ScriptedExpert() if policy == "expert" else policy, jobs, num_envs).run(out.append)
    return out


def same_episodes(a, b):
    """Success, steps and the executed actions exactly equal; visual conditioning to float tolerance (a batched
    teacher-forced pass sums in another order than a batch of one; its random draws are the episode's own).
    a, b: EpisodeResults, or rows of their COMPARED fields."""
    import numpy as np

    fields = lambda r: r if isinstance(r, dict) else {f: getattr(r, f) for f in COMPARED}  # noqa: E731
    key = lambda r: (r["blind"], r["task"], r["seed"])  # noqa: E731
    rows = [sorted((fields(r) for r in x), key=key) for x in (a, b)]
    assert [{k: v for k, v in r.items() if k != "vc"} for r in rows[0]] == [{k: v for k, v in r.items() if k != "vc"} for r in rows[1]]
    for x, y in zip(*rows):
        assert (x["vc"] is None) == (y["vc"] is None)
        if x["vc"] is not None:
            np.testing.assert_allclose(np.array(x["vc"]), np.array(y["vc"]), rtol=1e-3, atol=1e-5)
    return rows[0]


def test_slots_spread_over_the_tasks_and_keep_their_simulator_where_episodes_are_independent():
    """Meta-World: the queue takes the jobs in turn, and a freed slot takes the next episode of its own task
    (blind or not) before another task's, which would need a new simulator. LIBERO: one entry per job, in order."""
    from vista_exp.eval.expert import ScriptedExpert
    from vista_exp.eval.runner import Slot, VectorRunner

    EXPERT = ScriptedExpert()

    reach, drawer = (job("metaworld_mt10", t, [10**9 + i for i in range(3)]) for t in MW)
    blind_reach = dataclasses.replace(reach, blind=True)
    runner = VectorRunner(EXPERT, [reach, drawer, blind_reach], num_envs=2)
    pending = runner.queues()
    assert [(j.task, j.blind, s[0][0] - 10**9) for j, s in pending][:4] == [
        ("drawer-close-v3", False, 0),
        ("reach-v3", False, 0),
        ("reach-v3", True, 0),
        ("drawer-close-v3", False, 1),
    ]
    assert len(pending) == 9
    head = pending[0]
    on_reach = Slot(blind_reach, 10**9, True, None)
    picked, _ = runner.take(on_reach, pending)
    assert picked is reach and pending[0] is head and len(pending) == 8  # not the head: the slot's own task
    assert runner.take(on_reach, pending)[0] is blind_reach  # the blind variant plays in the same simulator
    while any(j.task == "reach-v3" for j, _ in pending):
        runner.take(on_reach, pending)
    assert runner.take(on_reach, pending)[0] is drawer  # its task is done: the next entry, in a fresh simulator
    assert runner.take(None, pending)[0] is drawer
    assert len(runner.queues(done={(False, "reach-v3", 10**9)})) == 8  # a finished episode is skipped

    libero = [job("libero_spatial", t, [0, 1]) for t in ("task_a", "task_b")]
    runner = VectorRunner(EXPERT, libero, num_envs=2)
    pending = runner.queues()
    assert [(j.task, len(s)) for j, s in pending] == [("task_a", 2), ("task_b", 2)]
    assert runner.take(Slot(libero[1], 0, True, None), pending)[0].task == "task_a"


@pytest.mark.slow
def test_libero_tasks_play_the_same_episodes_in_one_simulator_and_in_subprocess_slots():
    """LIBERO's episodes depend on what their simulator played before: a slot plays one task's episodes in order,
    in this process or in a subprocess, two tasks side by side."""
    from vista_exp.envs import LIBERO, task_names

    jobs = [job("libero_spatial", t, [0, 1]) for t in task_names(LIBERO, "libero_spatial")[:2]]
    assert len(same_episodes(played(jobs, num_envs=1), played(jobs, num_envs=2))) == 4


@pytest.mark.slow
def test_an_oft_policy_runs_vectorised_with_one_batched_pass(mw_policies):
    """OFT's actions are continuous: a batched pass equals single ones to float tolerance (not bit for bit, so
    the episodes are compared in their chunks, not their digests)."""
    import numpy as np

    from vista_exp.envs import METAWORLD, make_env
    from vista_exp.models import load_policy

    policies = mw_policies
    policy = load_policy(policies["oft"])
    images = []
    for task in MW:
        with make_env(METAWORLD, "metaworld_mt10", task, image_size=32) as env:
            images.append(env.reset(seed=10**9)["image"])
    instructions = ["reach the red goal", "close the drawer"]
    batched = policy.act(images, instructions)
    single = np.concatenate([policy.act([i], [t]) for i, t in zip(images, instructions)])
    np.testing.assert_allclose(batched, single, atol=1e-5)
    jobs = [job("metaworld_mt10", t, [10**9, 10**9 + 1], policy=str(policies["oft"]), max_steps=30) for t in MW]
    rows = played(jobs, policy, num_envs=2)
    assert sorted((r.task, r.seed) for r in rows) == sorted((t, s) for t in MW for s in (10**9, 10**9 + 1))
    assert all(r.steps == 30 or r.success for r in rows)


def test_failure_videos_on_request_in_one_simulator_and_in_subprocess_slots(tmp_path):
    """eval.video_failures: every failed episode is written to videos/failures/, beside the first episode's video."""
    seeds = [10**9, 10**9 + 1]
    for num_envs in (1, 2):
        videos = tmp_path / str(num_envs)
        # 6 steps: too few for the expert, so every episode fails
        jobs = [job("metaworld_mt10", "reach-v3", seeds, max_steps=6, video_dir=str(videos), video_failures=True)]
        results = played(jobs, num_envs=num_envs)
        assert not any(r.success for r in results)
        assert sorted(p.relative_to(videos).as_posix() for p in videos.rglob("*.mp4")) == [
            "failures/reach-v3_failed_1000000000.mp4",
            "failures/reach-v3_failed_1000000001.mp4",
            "reach-v3.mp4",
        ]
    plain = tmp_path / "plain"
    played([job("metaworld_mt10", "reach-v3", seeds, max_steps=6, video_dir=str(plain))])
    assert [p.name for p in plain.rglob("*.mp4")] == ["reach-v3.mp4"]  # off by default: the first episode only


def test_a_simulator_killed_mid_evaluation_is_one_message_naming_it(tmp_path):
    """An out-of-memory kill of a simulator subprocess (seen with 10 LIBERO simulators on 24 GiB) closes its pipe:
    the evaluation stops with a message naming the slot and the signal, not an EOFError traceback."""
    import threading

    import psutil

    from vista_exp.errors import VistaError

    def kill_a_simulator():
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            # the slots are forked by the evaluation's forkserver (a child of this process): its children
            servers = [c for c in psutil.Process().children() if "forkserver" in " ".join(c.cmdline())]
            sims = sorted((s for f in servers for s in f.children()), key=lambda c: c.pid)
            if len(sims) == 2:
                time.sleep(1.0)  # starting or stepping: both calls must end the same way
                sims[1].kill()
                return
            time.sleep(0.1)

    threading.Thread(target=kill_a_simulator, daemon=True).start()
    jobs = [job("metaworld_mt10", t, [10**9 + i for i in range(30)], max_steps=500) for t in MW]
    with pytest.raises(VistaError, match=r"simulator process died during evaluation \(slot 1: killed by signal SIGKILL\)") as err:
        played(jobs)
    assert "eval.num_envs" in err.value.fix
