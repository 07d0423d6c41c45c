"""What CALVIN's evaluation adds to calvin_env, exact to CALVIN's semantics, so that eval=calvin needs calvin_env
alone (CALVIN's calvin_models pins torch 1.13, Lightning 1.8 and Hydra 1.1, and its pyhash does not build on
Python 3.11).

- `scene_for_initial_condition`: a chain's symbolic initial state -> (robot_obs [15], scene_obs [24]) for
  calvin_env's reset, as CALVIN's get_env_state_for_initial_condition places it: the blocks on the table take
  the two table spots in an order shuffled, and each block is turned by a random angle, under numpy's global
  seed set to pyhash's FNV-1 (32 bit) of `str(initial_condition.values())`, then restored.
- `ORACLE_TASKS`: the task oracle's configuration (CALVIN's new_playtable_tasks.yaml), the argument of
  calvin_env.envs.tasks.Tasks: task -> [the base check, its arguments].
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator, Mapping

import numpy as np

FNV_PRIME_32 = 0x01000193


def fnv1_32(data: bytes, seed: int = 0) -> int:
    """FNV-1, 32 bit, from `seed` (pyhash's fnv1_32 starts from 0, not from FNV's offset basis)."""
    h = seed & 0xFFFFFFFF
    for byte in data:
        h = (h * FNV_PRIME_32) & 0xFFFFFFFF
        h ^= byte
    return h


def pyhash_fnv1_32(text: str) -> int:
    """pyhash.fnv1_32()(text) for a str: pyhash hashes a str's UTF-16 (little-endian) code units."""
    return fnv1_32(text.encode("utf-16-le"))


# the robot's neutral pose, and where the blocks go (CALVIN's get_env_state_for_initial_condition)
ROBOT_OBS = np.array(
    [
        0.02586889,
        -0.2313129,
        0.5712808,
        3.09045411,
        -0.02908596,
        1.50013585,
        0.07999963,
        -1.21779124,
        1.03987629,
        2.11978254,
        -2.34205014,
        -0.87015899,
        1.64119093,
        0.55344928,
        1.0,
    ]
)
BLOCK_ROT_Z_RANGE = (np.pi / 2 - np.pi / 8, np.pi / 2 + np.pi / 8)
BLOCK_SLIDER_LEFT = np.array([-2.40851662e-01, 9.24044687e-02, 4.60990009e-01])
BLOCK_SLIDER_RIGHT = np.array([7.03416330e-02, 9.24044687e-02, 4.60990009e-01])
BLOCK_TABLE = (np.array([5.00000896e-02, -1.20000177e-01, 4.59990009e-01]), np.array([2.29995412e-01, -1.19995140e-01, 4.59990010e-01]))


@contextlib.contextmanager
def numpy_global_seed(seed: int) -> Iterator[None]:
    """numpy's global random state seeded for the block, then restored (CALVIN draws from the global state)."""
    state = np.random.get_state()
    np.random.seed(seed)
    try:
        yield
    finally:
        np.random.set_state(state)


def scene_for_initial_condition(initial_condition: Mapping) -> tuple[np.ndarray, np.ndarray]:
    """(robot_obs [15], scene_obs [24]) for a CALVIN initial state, a dict in CALVIN's key order (led, lightbulb,
    slider, drawer, red_block, blue_block, pink_block, grasped): the order is part of the hashed string."""
    table = [spot.copy() for spot in BLOCK_TABLE]
    with numpy_global_seed(pyhash_fnv1_32(str(initial_condition.values()))):
        np.random.shuffle(table)
        scene = np.zeros(24)
        if initial_condition["slider"] == "left":
            scene[0] = 0.28
        if initial_condition["drawer"] == "open":
            scene[1] = 0.22
        if initial_condition["lightbulb"] == 1:
            scene[3] = 0.088
        scene[4] = initial_condition["lightbulb"]
        scene[5] = initial_condition["led"]
        spots = {"slider_right": BLOCK_SLIDER_RIGHT, "slider_left": BLOCK_SLIDER_LEFT}
        # each block: position [3], then its rotation about z at the block's 6th number
        scene[6:9] = spots.get(initial_condition["red_block"], table[0])
        scene[11] = np.random.uniform(*BLOCK_ROT_Z_RANGE)
        blue_on_table = table[1] if initial_condition["red_block"] == "table" else table[0]
        scene[12:15] = spots.get(initial_condition["blue_block"], blue_on_table)
        scene[17] = np.random.uniform(*BLOCK_ROT_Z_RANGE)
        scene[18:21] = spots.get(initial_condition["pink_block"], table[1])
        scene[23] = np.random.uniform(*BLOCK_ROT_Z_RANGE)
    return ROBOT_OBS.copy(), scene


def _rotate(block: str, degrees: int) -> list:
    return ["rotate_object", f"block_{block}", degrees]


ORACLE_TASKS: dict[str, list] = {
    **{f"rotate_{b}_block_{side}": _rotate(b, d) for b in ("red", "blue", "pink") for side, d in (("right", -60), ("left", 60))},
    **{
        f"push_{b}_block_{side}": ["push_object", f"block_{b}", x, 0]
        for b in ("red", "blue", "pink")
        for side, x in (("right", 0.1), ("left", -0.1))
    },
    "move_slider_left": ["move_door_rel", "base__slide", 0.15],
    "move_slider_right": ["move_door_rel", "base__slide", -0.15],
    "open_drawer": ["move_door_rel", "base__drawer", 0.12],
    "close_drawer": ["move_door_rel", "base__drawer", -0.12],
    **{
        f"lift_{b}_block_{where}": ["lift_object", f"block_{b}", z, "table", link]
        for b in ("red", "blue", "pink")
        for where, z, link in (("table", 0.05, "base_link"), ("slider", 0.03, "plank_link"), ("drawer", 0.05, "drawer_link"))
    },
    "place_in_slider": ["place_object", "table", "plank_link"],
    "place_in_drawer": ["place_object", "table", "drawer_link"],
    "stack_block": ["stack_objects"],
    "unstack_block": ["unstack_objects"],
    "turn_on_lightbulb": ["toggle_light", "lightbulb", 0, 1],
    "turn_off_lightbulb": ["toggle_light", "lightbulb", 1, 0],
    "turn_on_led": ["toggle_light", "led", 0, 1],
    "turn_off_led": ["toggle_light", "led", 1, 0],
    "push_into_drawer": ["push_object_into", ["block_red", "block_blue", "block_pink"], "table", "base_link", "table", "drawer_link"],
}
