"""Deterministic kills: Stage 0 (vista-train, the smoke model) killed by SIGKILL at each position of
tests/test_resume.py's KILLS, each on its own (kill, then one re-run), with and without augmentation and with
0 or 2 loader workers; the table says where each re-run resumed and whether it ended with the bytes of the
uninterrupted run without workers. The process kills itself there (VISTA_KILL_AT), so the table is the same on
any machine, however loaded.

Usage: python benchmarks/kill_positions.py
"""

from __future__ import annotations

import re
import shutil
import signal
import time

from common import OUT, machine, write_section
from test_resume import KILLS, train_stage0
from tqdm import tqdm

from vista_exp.data.synthetic import write_synthetic_store


def main() -> None:
    root = OUT / "kill_positions"
    shutil.rmtree(root, ignore_errors=True)
    # the test suite's store: 6 episodes of 32 px, 82 training frames (10 steps of 8 an epoch)
    store = write_synthetic_store(root / "store" / "synthetic", n_episodes=6, image_size=32, seed=0)
    started = time.perf_counter()
    reference = {}
    for augment in (True, False):
        job = root / f"whole-{augment}" / "job"
        job.parent.mkdir(parents=True)
        done = train_stage0(job, store, augment, workers=0)
        assert done.returncode == 0, done.stderr[-3000:]
        reference[augment] = (job / "policy" / "model.safetensors").read_bytes()
    cases = [(augment, workers, position) for augment in (True, False) for workers in (0, 2) for position in KILLS]
    rows = []
    for augment, workers, position in tqdm(cases, desc="kill positions"):
        job = root / f"{augment}-{workers}-{position}".replace(":", "_") / "job"
        job.parent.mkdir(parents=True)
        killed = train_stage0(job, store, augment, workers, kill_at=str(position))
        done = train_stage0(job, store, augment, workers)
        resumed = re.search(r"resumed at step (\d+)", done.stdout + done.stderr)
        equal = done.returncode == 0 and (job / "policy" / "model.safetensors").read_bytes() == reference[augment]
        rows.append(
            f"| {position} | {KILLS[position]} | {augment} | {workers} | "
            f"{'SIGKILL' if killed.returncode == -signal.SIGKILL else killed.returncode} | "
            f"{resumed.group(1) if resumed else 'start'} | {done.returncode} | {'yes' if equal else '**no**'} |"
        )
    minutes = (time.perf_counter() - started) / 60
    equal = sum(r.endswith("| yes |") for r in rows)
    write_section(
        "kill_positions",
        "\n".join(
            [
                "## Deterministic kills (`python benchmarks/kill_positions.py`)\n",
                f"{machine()}; {minutes:.0f} minutes. Stage 0, 12 steps of 8 samples (10 an epoch), a checkpoint every 2 "
                f"steps. {equal}/{len(rows)} re-runs ended with the uninterrupted run's bytes.\n",
                "| kill at step | position | augment | workers | killed | resumed from | re-run exit | same bytes |",
                "|---|---|---|---|---|---|---|---|",
                *rows,
            ]
        )
        + "\n",
    )


if __name__ == "__main__":
    main()
