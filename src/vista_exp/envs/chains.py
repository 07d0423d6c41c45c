"""The contracts of the long-horizon chain protocol that simulators implement: a symbolic world of scene
variables and task transitions (ChainWorld), a chain (an initial state and its subtasks) and the chain
adapter (ChainEnv: a scene played subtask after subtask without a reset). eval/chains.py samples, plays and
scores chains against these; envs/libero_chains.py and envs/calvin_adapter.py implement ChainEnv."""

from __future__ import annotations

import itertools
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

State = dict  # scene variable -> value (str or int)


@dataclass(frozen=True)
class Transition:
    """One way a task can apply: every variable in `condition` has that value (or one of a tuple of values);
    afterwards the variables in `effect` have those values."""

    condition: Mapping[str, object]
    effect: Mapping[str, object]

    def applies(self, state: State) -> bool:
        for key, wanted in self.condition.items():
            if isinstance(wanted, tuple):
                if state[key] not in wanted:
                    return False
            elif state[key] != wanted:
                return False
        return True

    def apply(self, state: State) -> State:
        return {**state, **self.effect}


@dataclass(frozen=True)
class ChainWorld:
    """tasks: name -> its transitions (in order); categories: name -> category (a chain's tasks differ in
    category); domain: variable -> its possible initial values (in order); keep(values) filters the initial
    assignments (values in the domain's order); name: see SHIPPED_DRAWS."""

    tasks: Mapping[str, tuple[Transition, ...]]
    categories: Mapping[str, int]
    domain: Mapping[str, tuple]
    keep: Callable[[tuple], bool]
    name: str = ""  # names the world's shipped draws (SHIPPED_DRAWS)

    def initial_states(self) -> list[State]:
        """Every kept assignment, in itertools.product order over the domain."""
        names = list(self.domain)
        return [dict(zip(names, values)) for values in itertools.product(*self.domain.values()) if self.keep(values)]

    def next_states(self, state: State, task: str) -> list[State]:
        return [t.apply(state) for t in self.tasks[task] if t.applies(state)]

    def is_valid(self, state: State, chain: Sequence[str]) -> bool:
        """Each task applies in exactly one way to the state the previous one left, and the categories differ."""
        if len({self.categories[t] for t in chain}) != len(chain):  # the cheap test first
            return False
        for task in chain:
            following = self.next_states(state, task)
            if len(following) != 1:
                return False
            state = following[0]
        return True


@dataclass(frozen=True)
class Chain:
    """An initial scene state and the subtasks to play from it."""

    initial_state: State
    tasks: tuple[str, ...]


class ChainEnv(Protocol):
    """A simulator behind the chain protocol (LIBERO scenes: envs/libero_chains.py; CALVIN: envs/calvin_adapter.py).

    start(chain, number) resets the scene to the chain's initial state and returns the image [S, S, 3] uint8;
    begin(task) marks a subtask's start (what the oracle compares against); step(action [D], render) -> image
    (None when render is false: nobody looks at that frame);
    achieved(task): the oracle, from the subtask's start and the scene now; instruction(task): its sentence."""

    action_dim: int

    def start(self, chain: Chain, number: int) -> np.ndarray: ...

    def begin(self, task: str) -> None: ...

    def step(self, action: np.ndarray, render: bool = True) -> np.ndarray | None: ...

    def achieved(self, task: str) -> bool: ...

    def instruction(self, task: str) -> str: ...
