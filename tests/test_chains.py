"""The long-horizon chain protocol: CALVIN's chain sampling and the chain scores."""

import clis
import numpy as np
import pytest

from vista_exp.envs.calvin_world import CALVIN_WORLD, INSTRUCTIONS
from vista_exp.errors import VistaError
from vista_exp.eval.chains import (
    SHIPPED_DRAWS,
    chain_length,
    chain_scores,
    evaluation_chains,
    read_chains,
    sample_chains,
    split_sizes,
    state_chains,
    write_chains,
)


def test_calvin_world_has_its_34_tasks_and_192_initial_scenes():
    assert len(CALVIN_WORLD.tasks) == 34 and set(INSTRUCTIONS) == set(CALVIN_WORLD.tasks)
    states = CALVIN_WORLD.initial_states()
    assert len(states) == 192
    for s in states:
        blocks = [s["red_block"], s["blue_block"], s["pink_block"]]
        assert blocks.count("table") in (1, 2) and blocks.count("slider_left") < 2 and s["grasped"] == 0


def test_preconditions_and_effects():
    w = CALVIN_WORLD
    state = {
        "led": 0,
        "lightbulb": 0,
        "slider": "right",
        "drawer": "closed",
        "red_block": "table",
        "blue_block": "slider_left",
        "pink_block": "table",
        "grasped": 0,
    }
    assert w.next_states(state, "close_drawer") == []
    assert w.is_valid(state, ["open_drawer", "lift_red_block_table", "place_in_drawer", "turn_on_led", "move_slider_left"])
    # the blue block sits behind the door's left side: reachable only with the door slid right (it is)
    assert w.is_valid(state, ["lift_blue_block_slider"])
    assert not w.is_valid(state, ["move_slider_left", "lift_blue_block_slider"])
    # two tasks of one category (both lights' category) are not a chain
    assert not w.is_valid(state, ["turn_on_led", "turn_on_lightbulb"])
    # stacking needs a held block and a free one on the table
    assert w.next_states({**state, "red_block": "grasped", "grasped": 1}, "stack_block")[0]["pink_block"] == "stacked_bottom"


def test_the_shipped_1000_chains_are_the_draw_valid_and_spread_over_every_initial_scene():
    """src/vista_exp/eval/calvin_chains.json was written by
    python -c "from vista_exp.eval.chains import sample_chains, write_chains; from vista_exp.envs.calvin_world import CALVIN_WORLD; write_chains(sample_chains(CALVIN_WORLD, 1000, 5, 0), 'src/vista_exp/eval/calvin_chains.json')"
    Redrawn here for a sample of initial scenes: each scene's chains, drawn alone, sit exactly where the draw's
    final shuffle puts them."""
    chains = read_chains(SHIPPED_DRAWS[("calvin", 1000, 5, 0)], CALVIN_WORLD)
    assert len(chains) == 1000 and all(len(c.tasks) == 5 for c in chains)
    assert all(CALVIN_WORLD.is_valid(c.initial_state, c.tasks) for c in chains)
    assert all(len(set(c.tasks)) == 5 for c in chains)
    scenes = {tuple(c.initial_state.values()) for c in chains}
    assert len(scenes) == 192  # 1000 over 192 scenes: 40 get 6 chains, the rest 5
    first = [c.tasks[0] for c in chains]
    assert len(set(first)) > 25  # every kind of task opens some chain
    states, sizes = CALVIN_WORLD.initial_states(), split_sizes(1000, 192)
    position = np.arange(1000)
    np.random.RandomState(0).shuffle(position)  # the draw's shuffle: chain k is the position[k]-th drawn
    where = {int(drawn): k for k, drawn in enumerate(position)}
    for i in (0, 1, 39, 40, 100, 191):  # scenes with 6 chains and with 5, both ends
        start = sum(sizes[:i])
        alone = state_chains(CALVIN_WORLD, states[i], i, sizes[i], 5, 0)
        assert [chains[where[start + j]] for j in range(sizes[i])] == alone


def test_fewer_chains_are_a_prefix_of_the_drawn_set_as_calvin_plays_them():
    chains = evaluation_chains(CALVIN_WORLD, n=7, drawn=1000, length=5, seed=0)
    assert chains == read_chains(SHIPPED_DRAWS[("calvin", 1000, 5, 0)])[:7]
    drawn = sample_chains(CALVIN_WORLD, n=20, length=3, seed=2)  # a set that does not ship is drawn
    assert evaluation_chains(CALVIN_WORLD, n=4, drawn=20, length=3, seed=2) == drawn[:4]
    assert sample_chains(CALVIN_WORLD, n=4, length=3, seed=2) != drawn[:4]  # which a draw of 4 is not
    with pytest.raises(VistaError, match="chains_drawn"):
        evaluation_chains(CALVIN_WORLD, n=21, drawn=20, length=3, seed=2)


def test_the_draw_is_seeded():
    draw = sample_chains(CALVIN_WORLD, n=40, length=5, seed=0)  # 40 initial scenes, each with its own stream
    assert sample_chains(CALVIN_WORLD, n=40, length=5, seed=0) == draw
    assert [c.tasks for c in sample_chains(CALVIN_WORLD, n=40, length=5, seed=1)] != [c.tasks for c in draw]


def test_chains_round_trip_through_a_file(tmp_path):
    chains = sample_chains(CALVIN_WORLD, n=20, length=3, seed=2)
    write_chains(chains, tmp_path / "chains.json")
    assert read_chains(tmp_path / "chains.json", CALVIN_WORLD) == chains
    (tmp_path / "bad.json").write_text('{"chains": [{"initial_state": {}, "tasks": ["fly"]}]}')
    with pytest.raises(VistaError, match="unknown tasks"):
        read_chains(tmp_path / "bad.json", CALVIN_WORLD)


def test_split_sizes_match_numpy_array_split():
    for n, parts in ((1000, 192), (7, 3), (3, 5)):
        assert split_sizes(n, parts) == [len(x) for x in np.array_split(range(n), parts)]


def test_average_length_and_success_at_k_by_hand():
    # five chains: failed at once, 1, 3, 5 (all) and 2 subtasks done
    outcomes = [[False], [True, False], [True, True, True, False], [True] * 5, [True, True, False]]
    lengths = [chain_length(o) for o in outcomes]
    assert lengths == [0, 1, 3, 5, 2]
    scores = chain_scores(lengths, length=5, resamples=2000)
    assert scores.success_at == (0.8, 0.6, 0.4, 0.2, 0.2)
    assert scores.average_length == pytest.approx(2.2)
    # the average length is the sum of the success rates at 1..5
    assert sum(scores.success_at) == pytest.approx(scores.average_length)
    low, high = scores.interval
    assert 0 <= low < 2.2 < high <= 5
    with pytest.raises(VistaError, match="0..5"):
        chain_scores([6])


# ----- playing chains in a real simulator: a LIBERO-90 scene, driven by the scripted planner


@pytest.mark.slow
def test_a_libero_scene_chain_keeps_the_scene_between_subtasks_and_counts_in_a_row():
    from vista_exp.envs.libero_chains import LiberoChainEnv
    from vista_exp.eval.chains import play_chain

    env = LiberoChainEnv("LIVING_ROOM_SCENE2", image_size=64)
    env.render = False
    try:
        assert len(env.tasks) == 5 and all("basket" in env.instruction(t) for t in env.tasks)
        chains = sample_chains(env.world, n=3, length=3, seed=0)
        results = []
        for number, chain in enumerate(chains):

            def planner(task, instruction):
                expert = env.expert(task, env.earlier)
                return lambda image: expert({})

            result = play_chain(env, chain, number, planner, steps_per_subtask=360)
            results.append(result)
            assert len(result.successes) == (3 if all(result.successes) else result.length + 1)
            # no reset within a chain: what the done subtasks put in the basket is still there at the end
            assert all(env.holds(t) for t in chain.tasks[: result.length])
            assert all(s <= 360 for s in result.steps)
        lengths = [r.length for r in results]
        assert sum(lengths) > 0  # the planner does some subtasks, so the oracle is seen to say yes
        scores = chain_scores(lengths, length=3)
        assert scores.average_length == pytest.approx(np.mean(lengths))
        assert scores.success_at[0] == pytest.approx(np.mean([n >= 1 for n in lengths]))
    finally:
        env.close()


@pytest.mark.slow
def test_vista_eval_plays_libero_chains_and_resumes_after_the_last_finished_chain(tmp_path):
    import json
    import os
    import sys
    from pathlib import Path

    vista_eval = Path(sys.executable).parent / "vista-eval"
    args = [
        str(vista_eval),
        "eval=libero_chains",
        "policy=expert",
        "eval.chains=2",
        "eval.chain_length=2",
        f"hydra.run.dir={tmp_path / 'run'}",
    ]
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    first = clis.run(args, capture_output=True, text=True, env=env, timeout=600)
    assert first.returncode == 0, first.stdout[-2000:] + first.stderr[-2000:]
    run = tmp_path / "run"
    results = json.loads((run / "results.json").read_text())
    lines = (run / "chains.jsonl").read_text().splitlines()
    lengths = [chain_length(json.loads(x)["successes"]) for x in lines]
    assert results["chains"] == 2 and results["average_length"] == pytest.approx(np.mean(lengths))
    assert "| expert |" in (run / "results.md").read_text()
    (run / "chains.jsonl").write_text(lines[0] + "\n")  # as if killed after the first chain
    second = clis.run(args, capture_output=True, text=True, env=env, timeout=600)
    assert second.returncode == 0 and "resumed after 1 finished chain" in second.stdout
    assert json.loads((run / "results.json").read_text()) == results
    from vista_exp.report.cli import write_report

    report = write_report(run).read_text()
    assert "## Chains: libero LIVING_ROOM_SCENE2 (2 chains)" in report and "| expert (8-4) |" in report
    assert f"{results['average_length']:.2f} [" in report
    latex = (run / "report.tex").read_text()
    assert "% Chains: libero LIVING_ROOM_SCENE2 (2 chains)" in latex and r"expert (8-4) & " in latex


def test_eval_calvin_without_calvin_env_says_how_to_install_it(tmp_path):
    import sys
    from pathlib import Path

    from vista_exp.envs.calvin_adapter import CalvinChainEnv

    with pytest.raises(VistaError, match="calvin_env") as err:
        CalvinChainEnv(tmp_path)
    assert "bash scripts/install_calvin.sh" in err.value.fix and (Path(__file__).parents[1] / "scripts" / "install_calvin.sh").exists()
    proc = clis.run(
        [
            str(Path(sys.executable).parent / "vista-eval"),
            "eval=calvin",
            "policy=expert",
            f"eval.dataset_path={tmp_path}",
            f"hydra.run.dir={tmp_path / 'run'}",
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 2 and "calvin_env" in proc.stderr + proc.stdout


def test_a_calvin_action_is_a_copy_with_the_gripper_exactly_plus_or_minus_one():
    """calvin_env asserts `gripper_action in (-1, 1)` and scales the array it gets in place (calvin_env's
    robot.py at the commit CALVIN pins): every trained head's gripper (a bin centre, a continuous value) crashed
    the first step, and the stored chunk was overwritten."""
    import numpy as np

    from vista_exp.envs.calvin_adapter import calvin_action

    chunk = np.array([[0.5, 0.1, -0.2, 0.0, 0.0, 0.3, 0.996], [0.5, 0.1, -0.2, 0.0, 0.0, 0.3, -0.004]], np.float32)
    first, second = calvin_action(chunk[0]), calvin_action(chunk[1])
    assert first[-1] == 1.0 and second[-1] == -1.0 and first.dtype == np.float64
    first[:3] *= 0.02  # what calvin_env does to the array it is given
    assert chunk[0, 0] == np.float32(0.5) and chunk[0, -1] == np.float32(0.996)
    assert calvin_action(np.zeros(7))[-1] == -1.0  # 0 closes, as CALVIN's evaluation scripts round it
    with pytest.raises(ValueError, match="7 numbers"):
        calvin_action(np.zeros(4))


def test_calvins_scenes_for_its_initial_states_without_calvin_models():
    """tests/fixtures/calvin_scenes.json holds what CALVIN's own get_env_state_for_initial_condition returned for
    each of the 192 initial states, run unmodified with pyhash 0.9.3 (tests/fixtures/make_calvin_scenes.py):
    our FNV-1 seed and both observations equal it exactly."""
    import json
    from pathlib import Path

    from vista_exp.envs.calvin_scene import fnv1_32, pyhash_fnv1_32, scene_for_initial_condition

    record = json.loads((Path(__file__).parent / "fixtures" / "calvin_scenes.json").read_text())
    assert record["pyhash"] == "0.9.3" and len(record["scenes"]) == 192
    assert fnv1_32(b"test") == record["fnv1_32"]["bytes test"] and pyhash_fnv1_32("test") == record["fnv1_32"]["str test"]
    before = np.random.get_state()[1].copy()
    for scene in record["scenes"]:
        state = scene["initial_state"]
        assert pyhash_fnv1_32(str(state.values())) == scene["seed"]
        robot_obs, scene_obs = scene_for_initial_condition(state)
        assert robot_obs.tolist() == scene["robot_obs"] and scene_obs.tolist() == scene["scene_obs"], state
    np.testing.assert_array_equal(np.random.get_state()[1], before)  # numpy's global stream is left as it was


def calvin_env_dataset(root):
    """A folder in the released dataset's layout as far as calvin_env's get_env reads it (validation/.hydra/
    merged_config.yaml), composed from calvin_env's own config: scene D, the static and gripper cameras."""
    from pathlib import Path

    import calvin_env
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    conf = Path(calvin_env.__file__).resolve().parents[1] / "conf"
    overrides = ["cameras=static_and_gripper", "scene=calvin_scene_D", "use_vr=false", "~vr_input", "~recorder"]
    with initialize_config_dir(config_dir=str(conf), version_base="1.1"):
        cfg = OmegaConf.to_container(compose("config_data_collection", overrides=overrides), resolve=True)
    cfg.pop("hydra", None)
    (root / "validation" / ".hydra").mkdir(parents=True)
    OmegaConf.save(OmegaConf.create(cfg), root / "validation" / ".hydra" / "merged_config.yaml")
    return root


@pytest.mark.slow
def test_a_trained_smoke_policy_plays_chains_in_the_real_calvin_env(store_path, tmp_path):
    """eval=calvin end to end in calvin_env (scripts/install_calvin.sh), with no calvin_models: 3 chains, each
    subtask cut to 20 steps (CALVIN's 360 take about 3 minutes a subtask on 2 cores)."""
    pytest.importorskip("calvin_env", reason="calvin_env is not installed (bash scripts/install_calvin.sh)")
    import json

    from conftest import compose_named

    from vista_exp.train import run as train

    dataset = calvin_env_dataset(tmp_path / "task_ABC_D")
    train(
        compose_named(
            "train",
            "profile=smoke",
            f"data.path={store_path}",
            "logger=csv",
            "trainer.progress_bar=none",
            f"output_dir={tmp_path / 'train'}",
        )
    )
    run = tmp_path / "eval"
    args = [
        f"policy={tmp_path / 'train' / 'policy'}",
        "eval=calvin",
        f"eval.dataset_path={dataset}",
        "eval.chains=3",
        "eval.steps_per_subtask=20",
    ]
    proc = clis.run(["vista-eval", *args, f"hydra.run.dir={run}"], capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "Exception ignored" not in proc.stderr  # calvin_env closed once
    results = json.loads((run / "results.json").read_text())
    lines = [json.loads(x) for x in (run / "chains.jsonl").read_text().splitlines()]
    assert results["chains"] == 3 and len(lines) == 3
    assert [x["tasks"] for x in lines] == [list(c.tasks) for c in read_chains(SHIPPED_DRAWS[("calvin", 1000, 5, 0)])[:3]]
