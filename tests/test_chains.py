"""The long-horizon chain protocol: CALVIN's chain sampling and the chain scores."""

import numpy as np
import pytest

from vista_exp.errors import VistaError
from vista_exp.eval.calvin_world import CALVIN_WORLD, INSTRUCTIONS
from vista_exp.eval.chains import chain_length, chain_scores, read_chains, sample_chains, split_sizes, write_chains


def test_calvin_world_has_its_34_tasks_and_192_initial_scenes():
    assert len(CALVIN_WORLD.tasks) == 34 and set(INSTRUCTIONS) == set(CALVIN_WORLD.tasks)
    states = CALVIN_WORLD.initial_states()
    assert len(states) == 192
    for s in states:
        blocks = [s["red_block"], s["blue_block"], s["pink_block"]]
        assert blocks.count("table") in (1, 2) and blocks.count("slider_left") < 2 and s["grasped"] == 0


def test_preconditions_and_effects():
    w = CALVIN_WORLD
    state = {"led": 0, "lightbulb": 0, "slider": "right", "drawer": "closed", "red_block": "table",
             "blue_block": "slider_left", "pink_block": "table", "grasped": 0}
    assert w.next_states(state, "close_drawer") == []
    assert w.is_valid(state, ["open_drawer", "lift_red_block_table", "place_in_drawer", "turn_on_led", "move_slider_left"])
    # the blue block sits behind the door's left side: reachable only with the door slid right (it is)
    assert w.is_valid(state, ["lift_blue_block_slider"])
    assert not w.is_valid(state, ["move_slider_left", "lift_blue_block_slider"])
    # two tasks of one category (both lights' category) are not a chain
    assert not w.is_valid(state, ["turn_on_led", "turn_on_lightbulb"])
    # stacking needs a held block and a free one on the table
    assert w.next_states({**state, "red_block": "grasped", "grasped": 1}, "stack_block")[0]["pink_block"] == "stacked_bottom"


@pytest.mark.slow
def test_1000_chains_of_5_valid_seeded_and_spread_over_every_initial_scene():
    chains = sample_chains(CALVIN_WORLD, n=1000, length=5, seed=0)
    assert len(chains) == 1000 and all(len(c.tasks) == 5 for c in chains)
    assert all(CALVIN_WORLD.is_valid(c.initial_state, c.tasks) for c in chains)
    assert all(len(set(c.tasks)) == 5 for c in chains)
    scenes = {tuple(c.initial_state.values()) for c in chains}
    assert len(scenes) == 192  # 1000 over 192 scenes: 40 get 6 chains, the rest 5
    first = [c.tasks[0] for c in chains]
    assert len(set(first)) > 25  # every kind of task opens some chain


def test_the_draw_is_seeded():
    draw = sample_chains(CALVIN_WORLD, n=200, length=5, seed=0)
    assert sample_chains(CALVIN_WORLD, n=200, length=5, seed=0) == draw
    assert [c.tasks for c in sample_chains(CALVIN_WORLD, n=200, length=5, seed=1)] != [c.tasks for c in draw]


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
