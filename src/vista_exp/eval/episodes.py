"""The evaluation logs: one JSON line per finished episode (episodes.jsonl) or chain (chains.jsonl), appended
and flushed as it finishes.

A killed evaluation keeps every episode it finished; a re-run reads them back (`resume`) and plays only the
rest. Each line carries the settings key of the evaluation that wrote it; lines of other settings are never
mixed in (a file holding them is an error that says so). Where episodes depend on what the simulator
played before them (LIBERO: one simulator per task, its state carried from episode to episode), a task
that was cut off midway is played again from its first episode, so the results equal an uninterrupted run's.
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from dataclasses import asdict
from pathlib import Path

from vista_exp.errors import VistaError
from vista_exp.eval.protocol import EvalJob
from vista_exp.eval.results import EpisodeResult
from vista_exp.fileio import append_jsonl, read_jsonl, write_jsonl


def key_of(blind: bool, task: str, seed: int) -> tuple[bool, str, int]:
    return bool(blind), str(task), int(seed)


class ResultLog:
    """A JSON-lines file of one evaluation's finished results, each line under its settings key."""

    def __init__(self, path: str | os.PathLike, settings: str, what: str):
        self.path, self.settings, self.what = Path(path), settings, what

    def read(self) -> list[dict]:
        """The lines already there (a cut last line dropped); another evaluation's lines are an error."""
        rows = read_jsonl(self.path)
        if any(r.get("settings") != self.settings for r in rows):
            raise VistaError(
                f"'{self.path}' holds {self.what} of another evaluation (other policy or settings)",
                "evaluate into another folder (hydra.run.dir=...), or remove that file",
            )
        return rows

    def rewrite(self, results: Iterable) -> None:
        """The file holds exactly these results (dataclasses) from now on."""
        write_jsonl(self.path, ({"settings": self.settings, **asdict(r)} for r in results))

    def append(self, result) -> None:
        """Record one finished result: one line, flushed to disk before the next one counts on it."""
        append_jsonl(self.path, {"settings": self.settings, **asdict(result)})


class EpisodesFile(ResultLog):
    def __init__(self, path: str | os.PathLike, settings: str):
        super().__init__(path, settings, "episodes")
        self.rows: dict[tuple[bool, str, int], EpisodeResult] = {}

    def resume(self, jobs: list[EvalJob], independent: bool) -> set[tuple[bool, str, int]]:
        """The planned episodes already in the file (their results kept); rewrites the file with exactly them."""
        planned = {key_of(j.blind, j.task, s): j for j in jobs for s in j.seeds}
        fields = set(EpisodeResult.__dataclass_fields__)
        for r in self.read():
            k = key_of(r["blind"], r["task"], r["seed"])
            if k in planned:
                self.rows[k] = EpisodeResult(**{f: v for f, v in r.items() if f in fields})
        if not independent:  # keep whole tasks only: a cut-off task restarts in a fresh simulator
            for job in jobs:
                keys = [key_of(job.blind, job.task, s) for s in job.seeds]
                if not all(k in self.rows for k in keys):
                    for k in keys:
                        self.rows.pop(k, None)
        self.rewrite(self.rows.values())
        return set(self.rows)

    def append(self, result: EpisodeResult) -> None:
        self.rows[key_of(result.blind, result.task, result.seed)] = result
        super().append(result)

    def results(self, jobs: list[EvalJob]) -> list[EpisodeResult]:
        """Every planned episode's result, in the fixed order (variant, task, seed)."""
        keys = sorted(key_of(j.blind, j.task, s) for j in jobs for s in j.seeds)
        missing = [k for k in keys if k not in self.rows]
        if missing:
            raise RuntimeError(f"{len(missing)} planned episodes have no result, e.g. {missing[0]}")
        return [self.rows[k] for k in keys]
