"""OpenVLA's BOUNDS_Q99 normalization of actions, from a dataset's statistics (stats.py)."""

from __future__ import annotations

from dataclasses import asdict

import numpy as np
import torch

from vista_exp.actions.stats import ActionStats
from vista_exp.errors import VistaError

_EPS = 1e-8


class Normalizer:
    """BOUNDS_Q99: a -> clip(2 (a - q01) / (q99 - q01 + 1e-8) - 1, -1, 1) on the masked dimensions.

    Unmasked dimensions (by convention the gripper) pass through unchanged; masked dimensions
    whose min equals max map to 0. `unnormalize` is OpenVLA's inverse: 0.5 (a + 1)(q99 - q01) + q01.
    Works on numpy arrays and torch tensors of shape [..., D].
    """

    def __init__(self, stats: ActionStats, mask: list[bool] | None = None):
        d = stats.action_dim
        mask = [True] * (d - 1) + [False] if mask is None else list(mask)
        if len(mask) != d:
            raise VistaError(
                f"the normalization mask has {len(mask)} entries but actions have {d} dimensions",
                f"set data.action_norm_mask to a list of {d} booleans",
            )
        self.stats = stats
        self.mask = np.asarray(mask, dtype=bool)
        self.low = np.asarray(stats.q01, dtype=np.float64)
        self.high = np.asarray(stats.q99, dtype=np.float64)
        self.constant = np.asarray(stats.min) == np.asarray(stats.max)

    @property
    def action_dim(self) -> int:
        return len(self.mask)

    def _arrays(self, like):
        if isinstance(like, torch.Tensor):

            def as_t(x):
                return torch.as_tensor(x, device=like.device)

            return as_t(self.mask), as_t(self.low).to(like.dtype), as_t(self.high).to(like.dtype), as_t(self.constant)
        return self.mask, self.low, self.high, self.constant

    def normalize(self, actions):
        mask, low, high, constant = self._arrays(actions)
        scaled = 2 * (actions - low) / (high - low + _EPS) - 1
        if isinstance(actions, torch.Tensor):
            scaled = scaled.clamp(-1, 1)
            out = torch.where(mask, scaled, actions)
            return torch.where(mask & constant, torch.zeros_like(out), out)
        scaled = np.clip(scaled, -1, 1)
        out = np.where(mask, scaled, actions)
        return np.where(mask & constant, 0.0, out)

    def unnormalize(self, actions):
        mask, low, high, _ = self._arrays(actions)
        raw = 0.5 * (actions + 1) * (high - low) + low
        if isinstance(actions, torch.Tensor):
            return torch.where(mask, raw, actions)
        return np.where(mask, raw, actions)

    def to_dict(self) -> dict:
        stats = {k: v for k, v in asdict(self.stats).items() if k != "shards"}  # which store shards: the store's business
        return {"stats": stats, "mask": self.mask.tolist()}

    @classmethod
    def from_dict(cls, d: dict) -> Normalizer:
        if not isinstance(d, dict) or "stats" not in d or "mask" not in d:
            raise VistaError("a policy's normalizer.json needs 'stats' and 'mask'", "the policy folder is damaged: train it again")
        return cls(ActionStats.from_json(d["stats"], "normalizer.json"), d["mask"])

    @classmethod
    def from_openvla(cls, statistics: dict, unnorm_key: str) -> Normalizer:
        """OpenVLA's dataset_statistics.json entry `unnorm_key` ({"action": {q01, q99, min, max, mean, std, mask},
        "num_transitions", "num_trajectories"}), e.g. libero_spatial_no_noops of a LIBERO fine-tuned release."""
        if unnorm_key not in statistics:
            raise VistaError(
                f"unnorm_key {unnorm_key!r} is not in the checkpoint's dataset statistics",
                f"use one of: {', '.join(sorted(statistics)) or '(none: the checkpoint has no statistics)'}",
            )
        entry = statistics[unnorm_key]
        a = entry["action"]
        stats = ActionStats(
            q01=list(a["q01"]),
            q99=list(a["q99"]),
            min=list(a["min"]),
            max=list(a["max"]),
            mean=list(a["mean"]),
            std=list(a["std"]),
            num_transitions=int(entry.get("num_transitions", 0)),
            num_episodes=int(entry.get("num_trajectories", 0)),
        )
        # no mask: every dimension un-normalised, as OpenVLA's predict_action defaults (np.ones_like(q01, bool))
        return cls(stats, [bool(m) for m in a.get("mask", [True] * len(a["q01"]))])

    def to_openvla(self) -> dict:
        """This normalizer as one entry of OpenVLA's dataset_statistics.json (what from_openvla reads back)."""
        s = self.stats
        action = {"mean": s.mean, "std": s.std, "max": s.max, "min": s.min, "q01": s.q01, "q99": s.q99, "mask": self.mask.tolist()}
        return {"action": action, "num_transitions": s.num_transitions, "num_trajectories": s.num_episodes}
