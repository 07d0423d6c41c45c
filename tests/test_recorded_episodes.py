"""The per-process runner's episodes on 12 cases, recorded per machine kind in tests/fixtures/runner_episodes.json:
Meta-World and LIBERO, the scripted expert and trained smoke policies (discrete and OFT), blind, VC, RHC 8-4 and
8-8. Whatever runner plays these cases must give these episodes: success, steps, the executed actions' digest
and the VC values, exactly."""

from __future__ import annotations

import os
from dataclasses import replace
from pathlib import Path

import pytest
import torch
from digests import same_as_recorded
from test_vector_eval import MW, job, sequential

os.environ.setdefault("MUJOCO_GL", "egl")

RECORDED = Path(__file__).parent / "fixtures" / "runner_episodes.json"
MW_SEEDS = [10**9, 10**9 + 1]


@pytest.fixture(scope="module")
def synthetic_policy(store_path, tmp_path_factory) -> Path:
    """A smoke Stage 0 on the synthetic store: 7-D actions, so LIBERO can play it (vista-train's entry point)."""
    from conftest import PINNED_THREADS, compose_named, train_pinned

    out = tmp_path_factory.mktemp("synthetic_policy")
    overrides = ["profile=smoke", f"threads={PINNED_THREADS}", f"data.path={store_path}", "logger=csv", "trainer.progress_bar=none"]
    train_pinned(compose_named("config", *overrides, f"output_dir={out}"))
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


def episodes(jobs: list, policy) -> list[list]:
    """[task, seed, blind, success, steps, actions digest, VC per query] of each episode, in a fixed order."""
    return sorted([r.task, r.seed, r.blind, r.success, r.steps, r.actions, r.vc] for r in sequential(jobs, policy))


@pytest.mark.slow
def test_the_per_process_runner_gives_the_recorded_episodes(mw_policies, synthetic_policy):
    from vista_exp.models import load_policy

    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # as the per-process runner's workers run (eval.threads=1): the float sums' order
    try:
        found = {}
        for name, (jobs, policy) in cases(mw_policies, synthetic_policy).items():
            found[name] = episodes(jobs, policy if policy == "expert" else load_policy(policy))
    finally:
        torch.set_num_threads(threads)
    assert len(found) == 12 and all(found.values())
    assert any(row[3] for row in found["metaworld expert 8-4"])  # the expert succeeds: the success path is in the record
    assert all(row[6] is not None for rows in (found["metaworld discrete VC"], found["libero discrete VC"]) for row in rows)
    same_as_recorded(RECORDED, found)
