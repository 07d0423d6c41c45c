"""CALVIN's symbolic play-table world (an envs/chains.py ChainWorld), for sampling its evaluation chains.

Scene variables: led, lightbulb (0/1), slider (the sliding door: right/left), drawer (closed/open), where
each block is (table, slider_right, slider_left, drawer, grasped, stacked_top, stacked_bottom) and whether
the hand holds a block. The 34 tasks, their preconditions, effects and categories, and the initial-state
filter are CALVIN's (its evaluation's multistep sequences); the task order is CALVIN's too, because the
seeded draw picks tasks by position. INSTRUCTIONS is CALVIN's validation annotation, one per task.
"""

from __future__ import annotations

from vista_exp.envs.chains import ChainWorld, Transition

BLOCKS = ("red", "blue", "pink")
IN_SLIDER = ("slider_right", "slider_left")


def _block(colour: str) -> str:
    return f"{colour}_block"


def _on_table(colour: str) -> tuple[Transition, ...]:
    """Rotating or pushing a block on the table leaves the symbolic state as it was."""
    b = _block(colour)
    return (Transition({b: "table", "grasped": 0}, {b: "table"}),)


def _tasks() -> dict[str, tuple[Transition, ...]]:
    tasks: dict[str, tuple[Transition, ...]] = {}
    for verb in ("rotate", "push"):
        for colour in BLOCKS:
            for side in ("right", "left"):
                tasks[f"{verb}_{colour}_block_{side}"] = _on_table(colour)
    tasks["move_slider_left"] = (Transition({"slider": "right", "grasped": 0}, {"slider": "left"}),)
    tasks["move_slider_right"] = (Transition({"slider": "left", "grasped": 0}, {"slider": "right"}),)
    tasks["open_drawer"] = (Transition({"drawer": "closed", "grasped": 0}, {"drawer": "open"}),)
    tasks["close_drawer"] = (Transition({"drawer": "open", "grasped": 0}, {"drawer": "closed"}),)
    for colour in BLOCKS:
        b, held = _block(colour), {_block(colour): "grasped", "grasped": 1}
        tasks[f"lift_{colour}_block_table"] = (Transition({b: "table", "grasped": 0}, held),)
        # a block in the cabinet can be reached when the door is slid to the other side
        tasks[f"lift_{colour}_block_slider"] = (
            Transition({b: "slider_left", "slider": "right", "grasped": 0}, held),
            Transition({b: "slider_right", "slider": "left", "grasped": 0}, held),
        )
        tasks[f"lift_{colour}_block_drawer"] = (Transition({b: "drawer", "drawer": "open", "grasped": 0}, held),)
    tasks["place_in_slider"] = tuple(
        Transition({_block(c): "grasped", "slider": door, "grasped": 1}, {_block(c): f"slider_{door}", "grasped": 0})
        for c in BLOCKS
        for door in ("right", "left")
    )
    tasks["place_in_drawer"] = tuple(
        Transition({_block(c): "grasped", "drawer": "open", "grasped": 1}, {_block(c): "drawer", "grasped": 0}) for c in BLOCKS
    )
    pairs = [(top, bottom) for top in BLOCKS for bottom in BLOCKS if top != bottom]
    tasks["stack_block"] = tuple(
        Transition(
            {_block(t): "grasped", _block(u): "table", "grasped": 1}, {_block(t): "stacked_top", _block(u): "stacked_bottom", "grasped": 0}
        )
        for t, u in pairs
    )
    tasks["unstack_block"] = tuple(
        Transition({_block(t): "stacked_top", _block(u): "stacked_bottom", "grasped": 0}, {_block(t): "table", _block(u): "table"})
        for t, u in pairs
    )
    tasks["turn_on_lightbulb"] = (Transition({"lightbulb": 0, "grasped": 0}, {"lightbulb": 1}),)
    tasks["turn_off_lightbulb"] = (Transition({"lightbulb": 1, "grasped": 0}, {"lightbulb": 0}),)
    tasks["turn_on_led"] = (Transition({"led": 0, "grasped": 0}, {"led": 1}),)
    tasks["turn_off_led"] = (Transition({"led": 1, "grasped": 0}, {"led": 0}),)
    # only the one block on the table, the other two in the cabinet
    tasks["push_into_drawer"] = tuple(
        Transition(
            {_block(c): "table", **{_block(o): IN_SLIDER for o in BLOCKS if o != c}, "drawer": "open", "grasped": 0},
            {_block(c): "drawer", "grasped": 0},
        )
        for c in BLOCKS
    )
    return tasks


def _categories(tasks) -> dict[str, int]:
    """A chain never holds two tasks of one category."""

    def category(name: str) -> int:
        if name.startswith(("rotate_", "push_")) and name != "push_into_drawer":
            return 1
        table = {
            "move_slider": 2,
            "open_drawer": 3,
            "close_drawer": 3,
            "place_in": 7,
            "turn_": 8,
            "push_into_drawer": 9,
            "stack_block": 10,
            "unstack_block": 11,
        }
        for prefix, number in table.items():
            if name.startswith(prefix):
                return number
        return {"table": 4, "slider": 5, "drawer": 6}[name.rsplit("_", 1)[1]]  # lift_<colour>_block_<where>

    return {name: category(name) for name in tasks}


def _keep(values: tuple) -> bool:
    """CALVIN's initial scenes: one or two blocks on the table, at most one on each side of the cabinet."""
    return values.count("table") in (1, 2) and values.count("slider_right") < 2 and values.count("slider_left") < 2


TASKS = _tasks()
CALVIN_WORLD = ChainWorld(
    tasks=TASKS,
    categories=_categories(TASKS),
    domain={
        "led": (0, 1),
        "lightbulb": (0, 1),
        "slider": ("right", "left"),
        "drawer": ("closed", "open"),
        "red_block": ("table", *IN_SLIDER),
        "blue_block": ("table", *IN_SLIDER),
        "pink_block": ("table", *IN_SLIDER),
        "grasped": (0,),
    },
    keep=_keep,
    name="calvin",
)

INSTRUCTIONS = {
    **{f"rotate_{c}_block_{s}": f"rotate the {c} block to the {s}" for c in BLOCKS for s in ("right", "left")},
    **{f"push_{c}_block_{s}": f"push the {c} block to the {s}" for c in BLOCKS for s in ("right", "left")},
    "move_slider_left": "slide the door to the left",
    "move_slider_right": "slide the door to the right",
    "open_drawer": "open the drawer",
    "close_drawer": "close the drawer",
    **{f"lift_{c}_block_table": f"pick up the {c} block" for c in BLOCKS},
    **{f"lift_{c}_block_slider": f"pick up the {c} block in the sliding cabinet" for c in BLOCKS},
    **{f"lift_{c}_block_drawer": f"grasp the {c} block in the drawer" for c in BLOCKS},
    "place_in_slider": "put the block in the sliding cabinet",
    "place_in_drawer": "put the block in the drawer",
    "push_into_drawer": "push the block into the drawer",
    "stack_block": "stack the blocks",
    "unstack_block": "unstack the blocks",
    "turn_on_lightbulb": "turn on the light bulb",
    "turn_off_lightbulb": "turn off the light bulb",
    "turn_on_led": "turn on the led light",
    "turn_off_led": "turn off the led light",
}
