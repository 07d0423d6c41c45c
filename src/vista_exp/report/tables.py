"""Results gathered from pipeline job folders, laid out as the paper's tables (Markdown and LaTeX).

Every `vista-run` job writes results.json (success rate, Wilson interval, per task, the pipeline's
settings). A report reads all of them under a run or multirun folder.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from vista_exp.errors import VistaError
from vista_exp.fileio import read_json

BASELINE = "openvla_8step"


@dataclass(frozen=True)
class Result:
    """One evaluated job: method name, settings and success."""

    folder: str
    method: str
    suite: str
    rhc: str                 # "8-4": plan H, execute 4
    gamma: float | None
    distill_loss: str | None
    head: str
    successes: int
    episodes: int
    success_rate: float
    ci95: tuple[float, float]
    per_task: dict


def collect(root: str | os.PathLike) -> list[Result]:
    """Every results.json written by vista-run below `root`."""
    root = Path(root)
    if not root.exists():
        raise VistaError(f"no run folder at '{root}'", "pass the folder of a vista-run job or multirun (hydra.sweep.dir)")
    results = []
    for path in sorted(root.rglob("results.json")):
        r = read_json(path)
        p = r.get("pipeline")
        if not p:
            continue  # a plain vista-eval folder: no method settings to report against
        s = p["settings"]
        variant = r["variants"]["policy"] if "variants" in r else r
        n = sum(t["episodes"] for t in r["per_task"].values())
        k = sum(t["successes"] for t in r["per_task"].values())
        results.append(Result(str(path.parent), s.get("experiment") or "run", r["suite"], r["rhc"], s.get("gamma"),
                              s.get("distill_loss"), s.get("head", "discrete"), k, n, float(variant["success_rate"]),
                              tuple(variant["ci95"]), r["per_task"]))
    if not results:
        raise VistaError(f"no vista-run results.json below '{root}'", "run `vista-run ...` (it writes results.json into each job folder)")
    return label_variants(results)


def label_variants(results: list[Result]) -> list[Result]:
    """Within one method, name the settings that differ between jobs (a gamma or loss sweep) in its label."""
    import dataclasses

    out = []
    for r in results:
        same = [x for x in results if x.method == r.method]
        parts = []
        if len({x.gamma for x in same}) > 1:
            parts.append(f"gamma={r.gamma:g}")
        if len({x.distill_loss for x in same}) > 1:
            parts.append(str(r.distill_loss))
        if len({x.head for x in same}) > 1:
            parts.append(r.head)
        out.append(dataclasses.replace(r, method=f"{r.method} ({', '.join(parts)})") if parts else r)
    return out


def _pool(rows: list[Result]) -> tuple[int, int]:
    return sum(r.successes for r in rows), sum(r.episodes for r in rows)


def method_by_rhc(results: list[Result]) -> tuple[list[str], list[str], dict[tuple[str, str], tuple[int, int]]]:
    """(methods, RHC settings, (method, rhc) -> (successes, episodes)), pooled over repeated jobs."""
    methods = sorted({r.method for r in results}, key=lambda m: (m != BASELINE, m))
    rhcs = sorted({r.rhc for r in results}, key=lambda x: [-int(v) for v in x.split("-")])
    cells = {}
    for m in methods:
        for h in rhcs:
            rows = [r for r in results if r.method == m and r.rhc == h]
            if rows:
                cells[(m, h)] = _pool(rows)
    return methods, rhcs, cells


def _rate(cell: tuple[int, int] | None) -> float | None:
    return None if cell is None or cell[1] == 0 else 100.0 * cell[0] / cell[1]


def method_table_markdown(results: list[Result]) -> str:
    """Success rate (%) per method and RHC, with the Wilson 95% interval and the delta against OpenVLA-8step."""
    from vista_exp.eval.stats import wilson_interval

    methods, rhcs, cells = method_by_rhc(results)
    lines = ["| method | " + " | ".join(f"RHC {h}" for h in rhcs) + " |", "|---|" + "---:|" * len(rhcs)]
    for m in methods:
        row = []
        for h in rhcs:
            c = cells.get((m, h))
            if c is None:
                row.append("")
                continue
            lo, hi = wilson_interval(*c)
            text = f"{_rate(c):.1f} [{100 * lo:.0f}, {100 * hi:.0f}] ({c[0]}/{c[1]})"
            base = _rate(cells.get((BASELINE, h)))
            if m != BASELINE and base is not None:
                text += f" ({_rate(c) - base:+.1f})"
            row.append(text)
        lines.append(f"| {m} | " + " | ".join(row) + " |")
    return "\n".join(lines)


def method_table_latex(results: list[Result]) -> str:
    methods, rhcs, cells = method_by_rhc(results)
    lines = [r"\begin{tabular}{l" + "c" * len(rhcs) + "}", r"\toprule",
             "Method & " + " & ".join(f"RHC {h}" for h in rhcs) + r" \\", r"\midrule"]
    for m in methods:
        row = []
        for h in rhcs:
            rate, base = _rate(cells.get((m, h))), _rate(cells.get((BASELINE, h)))
            cell = "" if rate is None else f"{rate:.1f}"
            if rate is not None and m != BASELINE and base is not None:
                cell += f" ({rate - base:+.1f})"
            row.append(cell)
        lines.append(m.replace("_", r"\_") + " & " + " & ".join(row) + r" \\")
    lines += [r"\bottomrule", r"\end{tabular}"]
    return "\n".join(lines)
