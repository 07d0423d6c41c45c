"""Chain evaluations (eval=libero_chains, eval=calvin) in the report: success at 1..L subtasks in a row and the
average length with its bootstrap interval, one row per evaluated job, in the paper's CALVIN table layout."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from vista_exp.fileio import read_json
from vista_exp.report.tables import render_table

CHAIN_CAPTION = "success (%) at 1..L subtasks in a row; average length [bootstrap 95% interval]"


@dataclass(frozen=True)
class ChainRow:
    folder: str
    method: str
    benchmark: str  # "calvin" or "libero LIVING_ROOM_SCENE2"
    rhc: str
    chains: int
    success_at: tuple[float, ...]
    average_length: float
    interval: tuple[float, float]


def collect_chains(root: str | os.PathLike) -> list[ChainRow]:
    """Every chain evaluation's results.json below `root` (a vista-run job's, or a plain vista-eval folder's)."""
    rows = []
    for path in sorted(Path(root).rglob("results.json")):
        if (path.parent / "COMPLETE").exists():
            continue  # an evaluation artifact: reported through the job that used it
        r = read_json(path)
        if r.get("protocol") != "chains":
            continue
        p = r.get("pipeline")
        method = (
            (p["settings"].get("experiment") if p else None) or Path(str(r.get("policy", "policy"))).parent.name or str(r.get("policy"))
        )
        scene = r.get("scene")
        rows.append(
            ChainRow(
                str(path.parent),
                method,
                f"{r['simulator']}{' ' + scene if scene else ''}",
                f"{r.get('horizon', 8)}-{r['execute_horizon']}",
                int(r["chains"]),
                tuple(r["success_at"]),
                float(r["average_length"]),
                tuple(r["average_length_ci95"]),
            )
        )
    return rows


def chain_sections(rows: list[ChainRow]) -> list[tuple]:
    """One report section per benchmark, for `tables.render_sections`: (title, caption, table(latex)), the
    table being method (RHC) | 1 | .. | L | avg. len [interval]."""
    out = []
    for benchmark in sorted({r.benchmark for r in rows}):
        mine = [r for r in rows if r.benchmark == benchmark]
        length = max(len(r.success_at) for r in mine)
        header = ["method", *[str(k) for k in range(1, length + 1)], "avg. len"]
        body = [
            (
                f"{r.method} ({r.rhc})",
                [f"{100 * s:.1f}" for s in r.success_at]
                + [""] * (length - len(r.success_at))
                + [f"{r.average_length:.2f} [{r.interval[0]:.2f}, {r.interval[1]:.2f}]"],
            )
            for r in mine
        ]
        chains = sorted({r.chains for r in mine})
        out.append(
            (
                f"Chains: {benchmark} ({'/'.join(map(str, chains))} chains)",
                CHAIN_CAPTION,
                lambda latex, header=header, body=body: render_table(header, body, latex),
            )
        )
    return out
