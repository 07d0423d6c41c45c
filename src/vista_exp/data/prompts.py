"""Prompt templates: the paper's instruction (and, later, track) prompt inside OpenVLA's wrapper."""

from __future__ import annotations

import string
import unicodedata
from dataclasses import dataclass

from vista_exp.errors import VistaError

INSTRUCTION = "What {H} step actions should the robot take to {task}?"
TRACK = "The visual trajectory depicts a way to {task}. What {H} step actions should the robot take to follow it?"
WRAPPER = "In: {prompt}\nOut: "


def _fields(text: str) -> set[str]:
    return {name for _, name, _, _ in string.Formatter().parse(text) if name is not None}


@dataclass(frozen=True)
class PromptTemplate:
    """template: the question with {task} (required) and {H} (optional); wrapper: with {prompt}."""

    template: str = INSTRUCTION
    wrapper: str = WRAPPER
    cleaning: str = "vista"  # how the instruction is cleaned before it goes in: CLEANING's keys

    def __post_init__(self):
        if self.cleaning not in CLEANING:
            raise VistaError(f"prompt cleaning {self.cleaning!r} is unknown", f"use one of {sorted(CLEANING)}")
        fields = _fields(self.template)
        if "task" not in fields:
            raise VistaError(
                f"the prompt template {self.template!r} has no {{task}} placeholder",
                "put {task} where the instruction goes, e.g. 'What {H} step actions should the robot take to {task}?'",
            )
        if fields - {"task", "H"}:
            raise VistaError(
                f"the prompt template {self.template!r} uses unknown placeholders {sorted(fields - {'task', 'H'})}",
                "use only {task} and {H}",
            )
        if _fields(self.wrapper) != {"prompt"}:
            raise VistaError(
                f"the prompt wrapper {self.wrapper!r} must contain exactly one {{prompt}} placeholder",
                "use OpenVLA's wrapper 'In: {prompt}\\nOut: '",
            )

    def render(self, task: str, horizon: int) -> str:
        return self.wrapper.format(prompt=self.template.format(task=CLEANING[self.cleaning](task), H=horizon))


def vista_cleaning(task: str) -> str:
    """Our training's: lower case as OpenVLA, and no trailing period, since the paper's prompt follows the
    task with "?"; NFC first, so an instruction typed with a combining accent ("cafe\u0301") and its precomposed
    twin ("caf\u00e9") are one prompt."""
    return unicodedata.normalize("NFC", task).strip().rstrip(".").lower()


def openvla_cleaning(task: str) -> str:
    """OpenVLA's, exactly (prismatic/vla/datasets/datasets.py, experiments/robot/openvla_utils.py): lower case only.
    A released snapshot was trained on these tokens, a trailing "." included."""
    return task.lower()


CLEANING = {"vista": vista_cleaning, "openvla": openvla_cleaning}
