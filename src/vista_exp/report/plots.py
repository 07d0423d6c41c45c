"""The report's figures (PNG): VC per token on the action grid, success against failure, VC per stage,
success rates with Wilson 95% intervals. Each returns the file it wrote, or None when the runs hold no
data for it (e.g. no rollout recorded VC)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from vista_exp.fileio import atomic_path, read_json
from vista_exp.report.tables import Result, method_by_rhc


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: Path) -> Path:
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=130, bbox_inches="tight")
    _plt().close(fig)
    return path


def _action_grid(ax, m: int, d: int) -> None:
    """Vertical lines between action steps (every D tokens: the paper's 7-token grid for 7-DoF actions)."""
    for x in range(d, m, d):
        ax.axvline(x - 0.5, color="0.85", lw=0.8, zorder=0)
    ax.set_xticks(np.arange(0, m, d))
    ax.set_xticklabels([str(i + 1) for i in range(len(range(0, m, d)))])
    ax.set_xlabel(f"action step (each {d} tokens)")


def query_vc(result: Result) -> tuple[np.ndarray, np.ndarray]:
    """(VC of every policy query [Q, M], success of its episode [Q]) from one job's rollouts."""
    rows, ok = [], []
    for e in result.episodes_detail:
        for q in e.get("vc") or []:
            rows.append(q)
            ok.append(bool(e["success"]))
    if not rows:
        return np.zeros((0, 0)), np.zeros(0, bool)
    return np.asarray(rows, float), np.asarray(ok, bool)


def _by_method(results: list[Result]) -> dict[str, tuple[np.ndarray, np.ndarray, int]]:
    out = {}
    for r in results:
        vc, ok = query_vc(r)
        if len(vc):
            have = out.get(r.method)
            d = vc.shape[1] // r.horizon
            out[r.method] = (vc, ok, d) if have is None else (np.concatenate([have[0], vc]), np.concatenate([have[1], ok]), d)
    return out


def vc_per_token(results: list[Result], path: Path) -> Path | None:
    """Mean VC per action token during rollouts, one line per method."""
    data = _by_method(results)
    if not data:
        return None
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 3))
    for method, (vc, _, d) in data.items():  # noqa: B007 (the grid below takes the curves' shared width and d)
        ax.plot(vc.mean(0), marker=".", lw=1.2, label=f"{method} ({len(vc)} queries)")
    _action_grid(ax, vc.shape[1], d)
    ax.set_ylabel("KL(clean || noised image)")
    ax.set_title("Visual conditioning per action token")
    ax.legend(fontsize=7)
    return _save(fig, path)


def vc_success_failure(results: list[Result], path: Path) -> Path | None:
    """Per method: mean and standard deviation of VC over the queries of successful and failed rollouts."""
    data = {m: v for m, v in _by_method(results).items() if v[1].any() or (~v[1]).any()}
    if not data:
        return None
    plt = _plt()
    fig, axes = plt.subplots(1, len(data), figsize=(5 * len(data), 3), squeeze=False)
    for ax, (method, (vc, ok, d)) in zip(axes[0], data.items()):
        for mask, label, colour in ((ok, "success", "tab:green"), (~ok, "failure", "tab:red")):
            if mask.any():
                mean, std = vc[mask].mean(0), vc[mask].std(0)
                x = np.arange(len(mean))
                ax.plot(x, mean, color=colour, label=f"{label} ({int(mask.sum())} queries)")
                ax.fill_between(x, mean - std, mean + std, color=colour, alpha=0.15)
        _action_grid(ax, vc.shape[1], d)
        ax.set_title(method)
        ax.set_ylabel("visual conditioning")
        ax.legend(fontsize=7)
    return _save(fig, path)


def stage_vc_files(results: list[Result]) -> list[tuple[Result, dict, dict]]:
    """(run, its pipeline stage entry, the stage's visual_conditioning.json) for every stage of the runs that
    recorded VC on its fixed frames; the one reader of those files (per-stage curves, per-seed claims)."""
    found = []
    for r in results:
        for s in r.stages:
            f = Path(s["artifact"]) / "visual_conditioning.json"
            if f.exists():
                found.append((r, s, read_json(f)))
    return found


def stage_curves(results: list[Result]) -> dict[str, tuple[list[float], int, str]]:
    """stage label -> (final VC curve, action dim, view) from the artifacts of the runs' pipelines."""
    curves = {}
    for _, s, v in stage_vc_files(results):
        curves.setdefault(f"{s['stage']} ({s['name']})", (v["curves"][-1]["vc"], int(v["action_dim"]), v["view"]))
    return curves


def vc_per_stage(results: list[Result], path: Path) -> Path | None:
    """The final VC curve of each stage on its fixed frames (Stages 0 and 2 plain, Stage 1 track view)."""
    curves = stage_curves(results)
    if not curves:
        return None
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 3))
    for label, (vc, d, view) in sorted(curves.items()):  # noqa: B007 (the grid below takes the curves' shared width and d)
        ax.plot(vc, marker=".", lw=1.2, label=f"{label}, {view} view")
    _action_grid(ax, len(vc), d)
    ax.set_ylabel("visual conditioning")
    ax.set_title("Visual conditioning per training stage")
    ax.legend(fontsize=7)
    return _save(fig, path)


def success_rates(results: list[Result], path: Path) -> Path:
    """Grouped bars: success rate per method and RHC with Wilson 95% intervals."""
    from vista_exp.eval.stats import wilson_interval

    methods, rhcs, cells = method_by_rhc(results)
    plt = _plt()
    fig, ax = plt.subplots(figsize=(max(4, 1.6 * len(methods)), 3))
    width = 0.8 / max(1, len(rhcs))
    for j, h in enumerate(rhcs):
        xs, ys, lo, hi = [], [], [], []
        for i, m in enumerate(methods):
            c = cells.get((m, h))
            if c is None:
                continue
            p = c[0] / max(c[1], 1)
            a, b = wilson_interval(*c)
            xs.append(i + (j - (len(rhcs) - 1) / 2) * width)
            ys.append(100 * p)
            lo.append(100 * (p - a))
            hi.append(100 * (b - p))
        ax.bar(xs, ys, width, yerr=[lo, hi], capsize=3, label=f"RHC {h}")
    ax.set_xticks(range(len(methods)))
    ax.set_xticklabels(methods, rotation=15, fontsize=8)
    ax.set_ylabel("success rate (%)")
    ax.set_ylim(0, 100)
    ax.legend(fontsize=7)
    return _save(fig, path)
