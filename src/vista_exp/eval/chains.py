"""Long-horizon chains (CALVIN's protocol), independent of the simulator.

A chain is an initial scene state and `length` subtasks played one after another without a reset: each
subtask has `steps_per_subtask` steps (CALVIN: 360) to be achieved, judged by a task oracle from the scene at
the subtask's start and now; the chain stops at its first failure. Its score is the number of subtasks done
in a row, 0..length. The report gives, for k = 1..length, the share of chains that completed at least k
subtasks, and the average length (the mean score) with a bootstrap interval over chains.

Which chains are played follows CALVIN's evaluation (its multistep sequence sampling): a symbolic world
(`ChainWorld`: each task's preconditions and effects on a few discrete scene variables, and a category per
task) defines the valid chains: every subtask applies to the state left by the previous one in exactly one
way, and no two subtasks of a chain share a category. The initial states are every assignment of the
variables a filter keeps; the n chains are split evenly over them (numpy's array_split sizes), each state
draws its chains by rejection (`length` distinct tasks at random, seeded with the state's index, until
enough are valid), and the list is shuffled with seed 0. With `seed=0` and CALVIN's world that is CALVIN's
own draw of its 1000 evaluation chains; another seed draws another set the same way.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vista_exp.envs.chains import Chain, ChainEnv, ChainWorld, State
from vista_exp.errors import VistaError
from vista_exp.fileio import read_json, write_json


def split_sizes(n: int, parts: int) -> list[int]:
    """How many of n items each of `parts` groups gets: the first n % parts get one more (numpy's array_split)."""
    return [n // parts + (1 if i < n % parts else 0) for i in range(parts)]


def sample_chains(world: ChainWorld, n: int = 1000, length: int = 5, seed: int = 0) -> list[Chain]:
    """n valid chains of `length` subtasks (see the module's docstring for the draw)."""
    if n < 1 or length < 1:
        raise VistaError(f"chains: n={n}, length={length}: both must be at least 1", "use e.g. n=1000, length=5 (CALVIN)")
    if length > len(world.tasks):
        raise VistaError(
            f"chains of {length} distinct subtasks from a world of {len(world.tasks)} tasks", f"use length <= {len(world.tasks)}"
        )
    states = world.initial_states()
    chains: list[Chain] = []
    for i, (state, count) in enumerate(zip(states, split_sizes(n, len(states)))):
        chains += state_chains(world, state, i, count, length, seed)
    np.random.RandomState(0 if seed == 0 else [seed]).shuffle(chains)
    return chains


def state_chains(world: ChainWorld, state: State, index: int, count: int, length: int, seed: int) -> list[Chain]:
    """The `count` chains initial state number `index` draws, in the order it draws them (before the shuffle)."""
    names = list(world.tasks)
    rng = np.random.RandomState(index if seed == 0 else [seed, index])  # seed 0: CALVIN's per-state seeding
    found: list[Chain] = []
    tries = 0
    while len(found) < count:
        # RandomState.choice(names, length, replace=False) is the head of permutation(len(names)): the same
        # draw, without choice's per-call checks and string array (millions of draws for 1000 chains)
        picked = tuple(names[j] for j in rng.permutation(len(names))[:length].tolist())
        tries += 1
        if world.is_valid(state, picked):
            found.append(Chain(dict(state), picked))
        elif tries > 100_000 and not found:
            raise VistaError(
                f"chains: no valid chain of {length} subtasks from the initial state {state}",
                "shorten the chains or fix the world's preconditions",
            )
    return found


# draws shipped with the package, (world name, n, length, seed) -> file: CALVIN's 1000 evaluation chains take
# about a minute to draw (tests/test_chains.py checks the file against the draw)
SHIPPED_DRAWS = {("calvin", 1000, 5, 0): Path(__file__).with_name("calvin_chains.json")}


def evaluation_chains(world: ChainWorld, n: int, drawn: int, length: int, seed: int) -> list[Chain]:
    """The first n of the `drawn` chains that sample_chains draws: CALVIN evaluates a prefix of its fixed 1000,
    so 100 chains are the first 100 of those 1000, not a draw of 100."""
    if not 1 <= n <= drawn:
        raise VistaError(
            f"chains: {n} chains to play from a draw of {drawn}", f"play between 1 and {drawn} chains, or draw more (eval.chains_drawn)"
        )
    shipped = SHIPPED_DRAWS.get((world.name, drawn, length, seed))
    chains = read_chains(shipped, world) if shipped else sample_chains(world, n=drawn, length=length, seed=seed)
    return chains[:n]


def write_chains(chains: Iterable[Chain], path: str | Path) -> None:
    write_json(
        Path(path), {"format": "vista-chains", "chains": [{"initial_state": c.initial_state, "tasks": list(c.tasks)} for c in chains]}
    )


def read_chains(path: str | Path, world: ChainWorld | None = None) -> list[Chain]:
    """Chains from a file written by write_chains (or by hand in its layout); checked against `world`."""
    data = read_json(Path(path))
    if not isinstance(data, dict) or not isinstance(data.get("chains"), list):
        raise VistaError(
            f"{path} is not a chains file (no 'chains' list)",
            'write it with vista_exp.eval.chains.write_chains: {"chains": [{"initial_state": {...}, "tasks": [...]}]}',
        )
    chains = []
    for k, item in enumerate(data["chains"]):
        try:
            chain = Chain(dict(item["initial_state"]), tuple(str(t) for t in item["tasks"]))
        except (KeyError, TypeError) as err:
            raise VistaError(f"{path}: chain {k} lacks {err}", "give every chain an initial_state and a tasks list") from None
        if world is not None:
            unknown = [t for t in chain.tasks if t not in world.tasks]
            if unknown:
                raise VistaError(f"{path}: chain {k} names unknown tasks {unknown}", f"use tasks of this world: {', '.join(world.tasks)}")
        chains.append(chain)
    return chains


# ----- scores


def chain_length(successes: Sequence[bool]) -> int:
    """Subtasks done in a row from the start of the chain."""
    done = 0
    for ok in successes:
        if not ok:
            break
        done += 1
    return done


@dataclass(frozen=True)
class ChainScores:
    """success_at[k-1]: share of chains that did at least k subtasks in a row; average_length: mean of the
    lengths, with its bootstrap 95% interval over chains."""

    chains: int
    success_at: tuple[float, ...]
    average_length: float
    interval: tuple[float, float]


def chain_scores(lengths: Sequence[int], length: int = 5, resamples: int = 10_000, seed: int = 0) -> ChainScores:
    """Scores of chains that reached `lengths` [n] (each 0..length)."""
    values = np.asarray(lengths, dtype=np.int64)
    if values.size == 0:
        raise VistaError("no chains were played: nothing to score", "play at least one chain")
    if values.min() < 0 or values.max() > length:
        raise VistaError(
            f"chain lengths must lie in 0..{length}; got {values.min()}..{values.max()}",
            "score chains with the length they were played with",
        )
    success = tuple(float((values >= k).mean()) for k in range(1, length + 1))
    rng = np.random.default_rng(seed)
    means = values[rng.integers(0, values.size, size=(resamples, values.size))].mean(1)
    low, high = np.quantile(means, [0.025, 0.975])
    return ChainScores(int(values.size), success, float(values.mean()), (float(low), float(high)))


# ----- playing chains


@dataclass(frozen=True)
class ChainResult:
    """number: the chain's index in the chain list; successes [<= length]: one per subtask played (the
    chain stops at the first failure); steps: simulator steps each played subtask took."""

    number: int
    tasks: tuple[str, ...]
    successes: tuple[bool, ...]
    steps: tuple[int, ...]

    @property
    def length(self) -> int:
        return chain_length(self.successes)


def play_chain(
    env: ChainEnv,
    chain: Chain,
    number: int,
    controller: Callable[[str, str], Callable[[np.ndarray], np.ndarray]],
    steps_per_subtask: int = 360,
) -> ChainResult:
    """Play one chain without a reset between subtasks. controller(task, instruction) -> act(image) -> action:
    a fresh controller per subtask (a policy's receding-horizon queue starts empty, as CALVIN resets its model).
    An `act` with a `looks_next()` method says whether it reads the next frame; the others are not rendered."""
    image = env.start(chain, number)
    successes, steps = [], []
    for task in chain.tasks:
        env.begin(task)
        act = controller(task, env.instruction(task))
        done, used = False, 0
        looks = getattr(act, "looks_next", lambda: True)
        while used < steps_per_subtask and not done:
            action = act(image)
            image = env.step(action, render=looks())
            used += 1
            done = env.achieved(task)  # judged after every step, as CALVIN's evaluation does
        successes.append(done)
        steps.append(used)
        if not done:
            break
    return ChainResult(number, tuple(chain.tasks), tuple(successes), tuple(steps))
