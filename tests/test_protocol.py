"""OpenVLA's data and evaluation protocol: step budget after the wait, render settings that travel with the
data, the evaluation centre crop, task ids, the 1-step prompt."""

import os

import numpy as np
import pytest
from conftest import compose_cfg
from omegaconf import OmegaConf

os.environ.setdefault("MUJOCO_GL", "egl")

from vista_exp.errors import VistaError  # noqa: E402


class StillPolicy:
    """Holds the arm still with the gripper open: never succeeds, so an episode runs to its step limit."""

    horizon = 8

    def act(self, images, instructions):
        chunk = np.zeros((len(images), self.horizon, 7), np.float32)
        chunk[..., -1] = -1.0
        return chunk


@pytest.mark.slow
def test_the_policy_gets_the_whole_libero_budget_after_the_wait():
    from vista_exp.envs import LIBERO, task_names
    from vista_exp.eval.protocol import EvalJob
    from vista_exp.eval.runner import VectorRunner

    job = EvalJob(
        policy="",
        env=LIBERO,
        suite="libero_spatial",
        task=task_names(LIBERO, "libero_spatial")[0],
        seeds=(0,),
        init_states=True,
        render_size=32,
        execute_horizon=8,
        max_steps=220,
        wait_steps=10,
        wait_action=(0.0,) * 6 + (-1.0,),
        env_seed=0,
    )
    results = []
    VectorRunner(StillPolicy(), [job], num_envs=1).run(results.append)
    [result] = results
    assert not result.success and result.steps == 220  # 210 when the wait ate into the budget


def saved_policy(tiny, tmp_path, **data):
    from vista_exp.models import save_policy

    vla, _ = tiny
    cfg = compose_cfg("profile=smoke", "output_dir=/tmp/x")
    return save_policy(vla, tmp_path / "policy", cfg.model, cfg.head, data={"suite": "libero_spatial", **data})


def eval_cfg(policy, *overrides):
    from conftest import CONF
    from hydra import compose, initialize_config_dir

    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        cfg = compose(config_name="eval", overrides=["eval=libero", f"policy={policy}", "output_dir=/tmp/x", *overrides])
    return cfg


def test_evaluation_renders_as_the_training_store_was_rendered(tiny, tmp_path):
    from vista_exp.evaluate import plan

    policy = saved_policy(tiny, tmp_path, render_size=256, fast_render=False, augment=True)
    jobs, setup = plan(eval_cfg(policy, "eval.tasks=[0]"))
    assert jobs[0].render_size == 256 and not jobs[0].fast_render and jobs[0].center_crop
    assert jobs[0].max_steps == 220 and jobs[0].env_seed == 0
    assert setup["protocol"] == {
        "policy_steps": 220,
        "wait_steps": 10,
        "wait_action": [0.0] * 6 + [-1.0],
        "init_states": True,
        "env_seed": 0,
        "render_size": 256,
        "fast_render": False,
        "center_crop": True,
        "image_pipeline": "policy",  # our own policy: its store's frames, not OpenVLA's JPEG + lanczos3
        "gripper": "env",
    }
    with pytest.raises(VistaError, match="eval.render_size=128 but the policy was trained on 256-px frames"):
        plan(eval_cfg(policy, "eval.render_size=128"))
    plan(eval_cfg(policy, "eval.render_size=256"))  # confirming the size is fine
    jobs, _ = plan(eval_cfg(saved_policy(tiny, tmp_path / "b", render_size=128, augment=False)))
    assert not jobs[0].center_crop and jobs[0].fast_render and len(jobs) == 10


def test_training_refuses_a_render_size_the_store_contradicts(cfg):
    from vista_exp.train import setup

    bad = OmegaConf.merge(cfg, {"data": {"render_size": 128}})
    with pytest.raises(VistaError, match="data.render_size=128 but the store .* holds 32-px frames"):
        setup(bad)


class RecordingPolicy:
    """Records the images the receding-horizon wrapper hands to the policy."""

    horizon = 8

    def __init__(self, size):
        self.spec = type("Spec", (), {"image_size": size, "resize": "area"})()
        self.seen = []

    def act(self, images, instructions):
        self.seen += images
        return np.zeros((len(images), self.horizon, 7), np.float32)


@pytest.mark.parametrize("crop", [False, True])
def test_centre_crop_at_evaluation_exactly_when_trained_with_augmentation(crop):
    from vista_exp.data.augment import center_crop, resize
    from vista_exp.eval.protocol import RecedingHorizonPolicy

    rng = np.random.default_rng(0)
    image = rng.integers(0, 255, (64, 64, 3), dtype=np.uint8)
    policy = RecordingPolicy(48)
    RecedingHorizonPolicy(policy, "x", 4, center_crop=crop)(image)
    want = center_crop(resize(image, 48)) if crop else image
    np.testing.assert_array_equal(policy.seen[0], want)


def test_tasks_by_libero_id_or_name():
    from vista_exp.envs import LIBERO, METAWORLD, resolve_tasks, task_names

    names = task_names(LIBERO, "libero_spatial")
    assert resolve_tasks(LIBERO, "libero_spatial", [0, 3]) == [names[0], names[3]]
    assert resolve_tasks(LIBERO, "libero_spatial", ["9", names[1]]) == [names[9], names[1]]
    assert resolve_tasks(METAWORLD, "metaworld_mt10", [1]) == [task_names(METAWORLD, "metaworld_mt10")[1]]
    with pytest.raises(VistaError, match=r"unknown task\(s\) \['10'\] for libero_spatial"):
        resolve_tasks(LIBERO, "libero_spatial", [10])


def test_openvla_1step_uses_openvlas_own_prompt():
    from vista_exp.train import prompts

    cfg = compose_cfg("experiment=openvla_1step", "output_dir=/tmp/x")
    instruction, _ = prompts(cfg)
    assert (
        instruction.render("Pick up the black bowl.", cfg.horizon)
        == "In: What action should the robot take to pick up the black bowl?\nOut: "
    )
    paper = compose_cfg("experiment=openvla_8step", "output_dir=/tmp/x")
    assert prompts(paper)[0].render("pick up the bowl", 8) == "In: What 8 step actions should the robot take to pick up the bowl?\nOut: "
