"""Episodes on 12 cases, recorded per machine kind in tests/fixtures/runner_episodes.json: Meta-World and LIBERO,
the scripted expert and trained smoke policies (discrete and OFT), blind, VC, RHC 8-4 and 8-8. The runner must
give these episodes: success, steps, the executed actions' digest and the VC values, exactly in one simulator
at one thread (as they were recorded), and with subprocess slots and a batched policy as far as a batch keeps
them (greedy tokens exactly, VC to float tolerance)."""

from __future__ import annotations

import contextlib
import os
from dataclasses import replace
from pathlib import Path

import pytest
import torch
from digests import same_as_recorded
from test_vector_eval import COMPARED, MW, job, played, same_episodes

os.environ.setdefault("MUJOCO_GL", "egl")

RECORDED = Path(__file__).parent / "fixtures" / "runner_episodes.json"
MW_SEEDS = [10**9, 10**9 + 1]


@pytest.fixture(scope="module")
def synthetic_policy(store_path, tmp_path_factory) -> Path:
    """A smoke Stage 0 on the synthetic store: 7-D actions, so LIBERO can play it (vista-train's entry point)."""
    from conftest import PINNED_THREADS, compose_named, train_pinned

    out = tmp_path_factory.mktemp("synthetic_policy")
    overrides = ["profile=smoke", f"threads={PINNED_THREADS}", f"data.path={store_path}", "logger=csv", "trainer.progress_bar=none"]
    train_pinned(compose_named("train", *overrides, f"output_dir={out}"))
    return out / "policy"


def cases(mw_policies: dict[str, Path], synthetic: Path) -> dict[str, tuple[list, object]]:
    """name -> (jobs, policy: "expert" or a policy folder)."""
    libero = [job("libero_spatial", "pick_up_the_black_bowl_between_the_plate_and_the_ramekin_and_place_it_on_the_plate", [0, 1])]
    discrete, oft = str(mw_policies["discrete"]), str(mw_policies["oft"])
    mw = lambda policy, **kw: [job("metaworld_mt10", t, MW_SEEDS, policy=policy, max_steps=40, **kw) for t in MW]  # noqa: E731
    return {
        "metaworld expert 8-4": ([job("metaworld_mt10", t, MW_SEEDS) for t in MW], "expert"),
        "metaworld expert 8-8": ([job("metaworld_mt10", t, MW_SEEDS, execute_horizon=8) for t in MW], "expert"),
        "metaworld expert blind": ([job("metaworld_mt10", t, MW_SEEDS, blind=True) for t in MW], "expert"),
        "metaworld discrete 8-4": (mw(discrete), discrete),
        "metaworld discrete 8-8": (mw(discrete, execute_horizon=8), discrete),
        "metaworld discrete blind": (mw(discrete, blind=True), discrete),
        "metaworld discrete VC": (mw(discrete, record_vc=True), discrete),
        "metaworld oft 8-4": (mw(oft), oft),
        "metaworld oft 8-8": (mw(oft, execute_horizon=8), oft),
        "libero expert 8-4": (libero, "expert"),
        "libero expert 8-8": ([replace(j, execute_horizon=8) for j in libero], "expert"),
        "libero discrete VC": ([replace(j, policy=str(synthetic), record_vc=True) for j in libero], str(synthetic)),
    }


def episodes(jobs: list, policy, num_envs: int = 1) -> list[list]:
    """[task, seed, blind, success, steps, actions digest, VC per query] of each episode, in a fixed order."""
    return sorted([r.task, r.seed, r.blind, r.success, r.steps, r.actions, r.vc] for r in played(jobs, policy, num_envs))


@contextlib.contextmanager
def one_thread():
    """torch at one thread, as the episodes were recorded (the float sums' order follows the thread count)."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(threads)


def loaded(policy):
    from vista_exp.models import load_policy

    return policy if policy == "expert" else load_policy(policy)


@pytest.mark.slow
def test_one_simulator_in_this_process_gives_the_recorded_episodes(mw_policies, synthetic_policy):
    with one_thread():
        found = {name: episodes(jobs, loaded(policy)) for name, (jobs, policy) in cases(mw_policies, synthetic_policy).items()}
    assert len(found) == 12 and all(found.values())
    assert all(row[3] for row in found["metaworld expert 8-4"])  # the expert succeeds: the success path is in the record
    assert all(row[6] is not None for rows in (found["metaworld discrete VC"], found["libero discrete VC"]) for row in rows)
    same_as_recorded(RECORDED, found)


@pytest.mark.slow
def test_subprocess_slots_and_a_batched_policy_give_the_recorded_episodes(mw_policies, synthetic_policy):
    """Three slots in subprocesses, the policy served in batches: the expert's and the greedy discrete head's
    episodes exactly, VC to float tolerance, blind and VC episodes side by side in one evaluation. Against the
    record where this machine kind has one, else against one simulator in this process."""
    import json

    from digests import machine_kind

    named = cases(mw_policies, synthetic_policy)
    recorded = json.loads(RECORDED.read_text()).get(machine_kind())

    def reference(*names) -> list[dict]:
        if recorded is not None:
            return [dict(zip(COMPARED, row)) for n in names for row in recorded[n]]
        with one_thread():
            return [dict(zip(COMPARED, row)) for n in names for row in episodes(named[n][0], loaded(named[n][1]))]

    expert_jobs, _ = named["metaworld expert 8-4"]
    same_episodes(played(expert_jobs, num_envs=3), reference("metaworld expert 8-4"))
    mixed = named["metaworld discrete VC"][0] + named["metaworld discrete blind"][0]
    policy = loaded(named["metaworld discrete VC"][1])
    found = same_episodes(played(mixed, policy, num_envs=3), reference("metaworld discrete VC", "metaworld discrete blind"))
    assert len(found) == 8 and all((r["vc"] is not None) == (not r["blind"]) for r in found)
