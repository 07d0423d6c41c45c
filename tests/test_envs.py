"""The simulator adapters, their scripted experts and the evaluation loop, on the real simulators."""

import os

import numpy as np
import pytest

os.environ.setdefault("MUJOCO_GL", "egl")

from vista_exp.envs import LIBERO, METAWORLD, make_env, task_names  # noqa: E402
from vista_exp.envs.rollout import noop_mask, run_expert_episode  # noqa: E402
from vista_exp.errors import VistaError  # noqa: E402
from vista_exp.eval.protocol import EvalJob, openvla_gripper  # noqa: E402
from vista_exp.eval.results import summarize  # noqa: E402
from vista_exp.eval.stats import wilson_interval  # noqa: E402

MW_TASKS = ["reach-v3", "drawer-close-v3", "button-press-topdown-v3", "window-open-v3"]


@pytest.mark.slow
def test_metaworld_adapter_resets_steps_renders_deterministically():
    with make_env(METAWORLD, "metaworld_mt10", "drawer-open-v3", image_size=48) as env:
        assert env.action_dim == 4 and env.instruction == "open the drawer"
        a = env.reset(seed=3)
        assert a["image"].shape == (48, 48, 3) and a["image"].dtype == np.uint8 and a["state"].shape == (39,)
        b = env.reset(seed=3)
        np.testing.assert_array_equal(a["image"], b["image"])
        assert not np.array_equal(env.reset(seed=4)["state"], b["state"])
        obs, success, done, info = env.step(np.array([0.0, 0.0, 0.0, -1.0]))
        assert obs["image"].shape == (48, 48, 3) and not done and success is False


@pytest.mark.slow
def test_metaworld_seed_whose_first_draw_the_task_rejects_resets_with_its_redrawn_vector():
    """reach-v3 rejects object and goal closer than 0.15 and draws again inside reset_model: seed 2000000006's
    first draw is 0.137 apart. Handed that vector frozen, the reset looped forever (an evaluation hung)."""
    seed = 2000000006
    with make_env(METAWORLD, "metaworld_mt10", "reach-v3", image_size=32) as env:
        space = env._env._random_reset_space
        first = np.random.default_rng(seed).uniform(space.low, space.high, size=space.low.size)
        assert np.linalg.norm(first[:2] - first[3:5]) < 0.15  # the case this test is about
        vec = env.random_init_state(seed)
        assert np.linalg.norm(vec[:2] - vec[3:5]) >= 0.15 and not np.array_equal(vec, first)
        np.testing.assert_array_equal(vec, env.random_init_state(seed))  # still a function of the seed
        obs = env.reset(seed=seed)  # returns (it used to spin here)
        np.testing.assert_allclose(env._env._target_pos, vec[3:], atol=1e-9)
        # a seed the task accepts at once keeps the plain first draw (stores made before stay valid)
        ok = np.random.default_rng(seed + 1).uniform(space.low, space.high, size=space.low.size)
        np.testing.assert_array_equal(env.random_init_state(seed + 1), ok)
        assert obs["image"].shape == (32, 32, 3)


@pytest.mark.slow
@pytest.mark.parametrize("task", MW_TASKS)
def test_metaworld_expert_solves_a_seeded_episode(task):
    with make_env(METAWORLD, "metaworld_mt10", task, image_size=32) as env:
        traj = run_expert_episode(env, env.expert(), seed=11)
        assert traj.success and traj.steps < env.max_steps


@pytest.mark.slow
def test_evaluation_loop_with_rhc_reaches_success_on_metaworld(tmp_path):
    from vista_exp.eval.expert import ScriptedExpert
    from vista_exp.eval.runner import VectorRunner

    job = EvalJob(
        policy="expert",
        env=METAWORLD,
        suite="metaworld_mt10",
        task="drawer-close-v3",
        seeds=(10**9, 10**9 + 1),
        init_states=False,
        render_size=32,
        execute_horizon=4,
        max_steps=300,
        wait_steps=0,
        wait_action=(0.0, 0.0, 0.0, -1.0),
        gripper="env",
        blind=False,
        video_dir=str(tmp_path),
    )
    results = []
    VectorRunner(ScriptedExpert(), [job], num_envs=1).run(results.append)
    summary = summarize(results)
    assert summary["success_rate"] > 0 and summary["per_task"]["drawer-close-v3"]["episodes"] == 2
    assert (tmp_path / "drawer-close-v3.mp4").stat().st_size > 0


@pytest.mark.slow
def test_libero_adapter_and_planner_on_spatial():
    task = task_names(LIBERO, "libero_spatial")[0]
    with make_env(LIBERO, "libero_spatial", task, image_size=48) as env:
        assert env.action_dim == 7 and env.max_steps == 220 and "black bowl" in env.instruction
        init = env.init_states()
        assert init.shape[0] == 50
        obs = env.reset(seed=0, init_state=init[0])
        assert obs["image"].shape == (48, 48, 3) and obs["image"].dtype == np.uint8
        obs, success, done, _ = env.step(np.zeros(7))
        assert not done
        traj = run_expert_episode(env, env.expert(), seed=0, cameras=())  # the planner acts on state, unrendered
        assert traj.success


@pytest.mark.slow
def test_libero_planner_takes_a_bowl_out_of_a_drawer():
    task = task_names(LIBERO, "libero_spatial")[4]
    assert "drawer" in task
    with make_env(LIBERO, "libero_spatial", task, image_size=32) as env:
        assert run_expert_episode(env, env.expert(), seed=0, cameras=()).success


@pytest.mark.slow
def test_libero_planner_on_object():
    task = task_names(LIBERO, "libero_object")[1]  # the cream cheese: a flat box, grasped across its narrow side
    with make_env(LIBERO, "libero_object", task, image_size=32) as env:
        assert env.max_steps == 280 and "basket" in env.instruction
        lo, hi = env.object_aabb("cream_cheese_1")
        assert (hi > lo).all()
        assert run_expert_episode(env, env.expert(), seed=0, cameras=()).success


def test_unknown_suite_and_task_are_clear_errors():
    with pytest.raises(VistaError, match="unknown suite"):
        make_env(METAWORLD, "metaworld_mt11", "reach-v3")
    with pytest.raises(VistaError, match="unknown task"):
        make_env(METAWORLD, "metaworld_mt10", "fly-v3")


def test_bad_render_backend_names_the_choices(monkeypatch):
    monkeypatch.setenv("MUJOCO_GL", "directx")
    with pytest.raises(VistaError, match="osmesa"):
        make_env(METAWORLD, "metaworld_mt10", "reach-v3")


def test_noop_rule_and_openvla_gripper():
    a = np.array([[0, 0, 0, 0, 0, 0, -1], [0, 0, 0, 0, 0, 0, -1], [0, 0, 0, 0, 0, 0, 1], [0.1, 0, 0, 0, 0, 0, 1]], float)
    # OpenVLA's regeneration compares with the last kept step: before one is kept, every motionless step is a no-op
    assert noop_mask(a).tolist() == [True, True, True, False]
    b = np.array([[0.1, 0, 0, 0, 0, 0, -1], [0, 0, 0, 0, 0, 0, -1], [0, 0, 0, 0, 0, 0, -1], [0, 0, 0, 0, 0, 0, 1]], float)
    assert noop_mask(b).tolist() == [False, True, True, False]  # the gripper closing is kept
    np.testing.assert_array_equal(openvla_gripper(np.array([[0.0] * 6 + [1.0], [0.0] * 6 + [0.0]]))[:, -1], [-1, 1])


def test_wilson_interval_hand_values():
    lo, hi = wilson_interval(5, 10)
    assert abs(lo - 0.2366) < 1e-3 and abs(hi - 0.7634) < 1e-3
    assert wilson_interval(0, 10)[0] == 0.0 and wilson_interval(10, 10)[1] == 1.0


@pytest.mark.parametrize("suite", ["metaworld_mt10", "libero_spatial"])
def test_skipping_unobserved_renders_changes_no_frame_and_no_state(suite):
    """step(render=False) skips only the camera images: the frames rendered every 4th step (where a policy
    with RHC 8-4 looks) and every state equal those of a run that renders each step."""

    def play(lazy: bool):
        adapter = LIBERO if suite.startswith("libero") else METAWORLD
        task = task_names(adapter, suite)[0]
        env = make_env(adapter, suite, task, image_size=48, **({"seed": 0} if suite.startswith("libero") else {}))
        env.reset(init_state=env.init_states()[0]) if suite.startswith("libero") else env.reset(seed=3)
        rng, seen = np.random.default_rng(0), []
        for k in range(12):
            obs, _, _, _ = env.step(rng.uniform(-1, 1, env.action_dim), render=not lazy or k % 4 == 3)
            assert ("image" in obs) == (not lazy or k % 4 == 3)
            seen.append((obs["state"], obs.get("image") if k % 4 == 3 else None))
        env.close()
        return seen

    full, lazy = play(False), play(True)
    for (state_a, image_a), (state_b, image_b) in zip(full, lazy):
        np.testing.assert_array_equal(state_a, state_b)
        if image_a is not None:
            np.testing.assert_array_equal(image_a, image_b)
