"""Action discretization (OpenVLA's 256 bins) and BOUNDS_Q99 normalization."""

from vista_exp.actions.normalizer import ActionStats, Normalizer
from vista_exp.actions.tokenizer import ActionTokenizer

__all__ = ["ActionStats", "ActionTokenizer", "Normalizer"]
