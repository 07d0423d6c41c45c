"""One episode's result, and a task's summary: success rates with Wilson 95% intervals."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np


@dataclass
class EpisodeResult:
    task: str
    seed: int
    success: bool
    steps: int
    policy_seconds: float
    sim_seconds: float
    blind: bool = False
    vc: list[list[float]] | None = None  # per policy query: VC per action token [M]
    actions: str | None = None  # action_digest of the executed actions


def action_digest(actions: list[np.ndarray]) -> str:
    """sha256 of the executed actions (float32): two runs executed the same actions iff their digests agree."""
    import hashlib

    return hashlib.sha256(np.asarray(actions, np.float32).tobytes()).hexdigest()[:16]


def summarize(results: list[EpisodeResult]) -> dict:
    """Per-task and mean success with Wilson 95% intervals; wall time split into simulator and policy."""
    from vista_exp.eval.stats import wilson_interval

    per_task = {}
    for task in sorted({r.task for r in results}):
        rows = [r for r in results if r.task == task]
        s = sum(r.success for r in rows)
        per_task[task] = {
            "success_rate": s / len(rows),
            "successes": s,
            "episodes": len(rows),
            "ci95": list(wilson_interval(s, len(rows))),
            "mean_steps": float(np.mean([r.steps for r in rows])),
        }
    s, n = sum(r.success for r in results), len(results)
    policy_s, sim_s = sum(r.policy_seconds for r in results), sum(r.sim_seconds for r in results)
    return {
        "success_rate": s / max(n, 1),
        "successes": s,
        "episodes": n,
        "ci95": list(wilson_interval(s, n)),
        "task_mean_success_rate": float(np.mean([t["success_rate"] for t in per_task.values()])) if per_task else 0.0,
        "per_task": per_task,
        "policy_seconds": round(policy_s, 2),
        "sim_seconds": round(sim_s, 2),
        "episodes_detail": [asdict(r) for r in results],
    }


def markdown_table(summaries: dict[str, dict]) -> str:
    """Columns: one per evaluated variant (e.g. policy, blind baseline); rows: tasks + mean."""
    names = list(summaries)
    tasks = sorted({t for s in summaries.values() for t in s["per_task"]})
    head = "| task | " + " | ".join(names) + " |"
    lines = [head, "|---|" + "---:|" * len(names)]

    def cell(d):
        lo, hi = d["ci95"]
        return f"{100 * d['success_rate']:.0f}% [{100 * lo:.0f}, {100 * hi:.0f}] ({d['successes']}/{d['episodes']})"

    for t in tasks:
        lines.append(f"| {t} | " + " | ".join(cell(summaries[n]["per_task"][t]) for n in names) + " |")
    lines.append("| **mean** | " + " | ".join(cell(summaries[n]) for n in names) + " |")
    return "\n".join(lines)
