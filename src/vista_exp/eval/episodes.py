"""The episodes file: one JSON line per finished episode, appended and flushed as it finishes.

A killed evaluation keeps every episode it finished; a re-run reads them back (`resume`) and plays only the
rest. Each line carries the settings key of the evaluation that wrote it; lines of other settings are never
mixed in (a file holding only those is an error that says so). Where episodes depend on what the simulator
played before them (LIBERO: one simulator per task, its state carried from episode to episode), a task
that was cut off midway is played again from its first episode, so the results equal an uninterrupted run's.
"""

from __future__ import annotations

import os
from dataclasses import asdict
from pathlib import Path

from vista_exp.errors import VistaError
from vista_exp.eval.runner import EpisodeResult, EvalJob
from vista_exp.fileio import append_jsonl, read_jsonl, write_jsonl


def key_of(blind: bool, task: str, seed: int) -> tuple[bool, str, int]:
    return bool(blind), str(task), int(seed)


class EpisodesFile:
    def __init__(self, path: str | os.PathLike, settings: str):
        self.path, self.settings = Path(path), settings
        self.rows: dict[tuple[bool, str, int], EpisodeResult] = {}

    def resume(self, jobs: list[EvalJob], independent: bool) -> set[tuple[bool, str, int]]:
        """The planned episodes already in the file (their results kept); rewrites the file with exactly them."""
        rows = read_jsonl(self.path)
        mine = [r for r in rows if r.get("settings") == self.settings]
        if rows and not mine:
            raise VistaError(
                f"'{self.path}' holds episodes of another evaluation (other policy or settings)",
                "evaluate into another folder (hydra.run.dir=...), or remove that file",
            )
        planned = {key_of(j.blind, j.task, s): j for j in jobs for s in j.seeds}
        fields = set(EpisodeResult.__dataclass_fields__)
        for r in mine:
            k = key_of(r["blind"], r["task"], r["seed"])
            if k in planned:
                self.rows[k] = EpisodeResult(**{f: v for f, v in r.items() if f in fields})
        if not independent:  # keep whole tasks only: a cut-off task restarts in a fresh simulator
            for job in jobs:
                keys = [key_of(job.blind, job.task, s) for s in job.seeds]
                if not all(k in self.rows for k in keys):
                    for k in keys:
                        self.rows.pop(k, None)
        write_jsonl(self.path, (self._row(r) for r in self.rows.values()))
        return set(self.rows)

    def _row(self, result: EpisodeResult) -> dict:
        return {"settings": self.settings, **asdict(result)}

    def append(self, result: EpisodeResult) -> None:
        """Record a finished episode: one line, flushed to disk before the next episode counts on it."""
        self.rows[key_of(result.blind, result.task, result.seed)] = result
        append_jsonl(self.path, self._row(result))

    def results(self, jobs: list[EvalJob]) -> list[EpisodeResult]:
        """Every planned episode's result, in the fixed order (variant, task, seed)."""
        keys = sorted(key_of(j.blind, j.task, s) for j in jobs for s in j.seeds)
        missing = [k for k in keys if k not in self.rows]
        if missing:
            raise RuntimeError(f"{len(missing)} planned episodes have no result, e.g. {missing[0]}")
        return [self.rows[k] for k in keys]
