"""Per-dimension action statistics of a dataset (q01, q99, min, max, mean, std), the numbers OpenVLA's
BOUNDS_Q99 normalization is built from. numpy only: a store, and the worker processes that write one, read
them without importing torch."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from vista_exp.errors import VistaError
from vista_exp.fileio import read_json, write_json


@dataclass
class ActionStats:
    """Statistics of one dataset's actions, each a list of D floats."""

    q01: list[float]
    q99: list[float]
    min: list[float]
    max: list[float]
    mean: list[float]
    std: list[float]
    num_transitions: int
    num_episodes: int
    shards: dict[str, int] | None = None  # the store's shards these describe (name -> episodes); None = not recorded

    @property
    def action_dim(self) -> int:
        return len(self.q01)

    @classmethod
    def from_actions(cls, actions: np.ndarray, num_episodes: int) -> ActionStats:
        """actions [N, D] (all transitions of the dataset)."""
        a = np.asarray(actions, dtype=np.float64)
        if a.ndim != 2 or a.shape[0] == 0:
            raise VistaError(
                f"cannot compute action statistics from an array of shape {a.shape}",
                "the dataset needs at least one transition with actions [T, D]",
            )
        return cls(
            q01=np.quantile(a, 0.01, axis=0).tolist(),
            q99=np.quantile(a, 0.99, axis=0).tolist(),
            min=a.min(0).tolist(),
            max=a.max(0).tolist(),
            mean=a.mean(0).tolist(),
            std=a.std(0).tolist(),
            num_transitions=int(a.shape[0]),
            num_episodes=int(num_episodes),
        )

    def save(self, path: str | Path) -> None:
        write_json(path, asdict(self))

    @classmethod
    def load(cls, path: str | Path) -> ActionStats:
        return cls.from_json(read_json(path), str(path))

    @classmethod
    def from_json(cls, d, source: str) -> ActionStats:
        """Statistics from their JSON form, checked: every field present, D finite values in each list."""
        names = ("q01", "q99", "min", "max", "mean", "std")
        fix = (
            "delete it: a store recomputes stats.json from its shards (a policy's normalizer.json is written "
            "when it is trained: train it again)"
        )
        if not isinstance(d, dict) or any(k not in d for k in (*names, "num_transitions", "num_episodes")):
            raise VistaError(
                f"'{source}' is not a set of action statistics (it needs {', '.join(names)}, num_transitions, num_episodes)", fix
            )
        values = [np.asarray(d[k], dtype=np.float64) if isinstance(d[k], list) else np.asarray([np.nan]) for k in names]
        if len({v.shape for v in values}) != 1 or values[0].ndim != 1 or not all(np.isfinite(v).all() for v in values):
            raise VistaError(
                f"the action statistics in '{source}' are not {len(values[0])} finite numbers per field (NaN, inf or ragged lists)", fix
            )
        return cls(**{k: d[k] for k in (*names, "num_transitions", "num_episodes")}, shards=d.get("shards"))
