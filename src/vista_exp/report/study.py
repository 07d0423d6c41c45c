"""Statistics over seeds: paired success differences, visual-conditioning claims, and the verdicts.

Success differences pair episodes: two runs are compared on the episodes they both played, matched by
training seed, task and episode seed (the same reset in both), so the difference of two methods is not
blurred by which goals each happened to draw. Their 95% interval is a two-level bootstrap: resample the
training seeds with replacement, then the paired episodes within each drawn seed. With one seed only the
episode level remains (the interval then says nothing of seed-to-seed variation).

Visual-conditioning claims are one number per training seed (e.g. the mean VC of a seed's successful
rollouts minus that of its failed ones); their interval is Student's t over the seeds, which at three
seeds is wide (t = 4.30): the honest width of three runs.

A verdict compares the measured interval with the paper's claim: reproduced when it excludes 0 on the
paper's side; not reproduced when it excludes 0 on the other side, or excludes the paper's effect size
while covering 0 (the data rule out an effect as large as the paper's); inconclusive otherwise.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vista_exp.report.tables import BASELINE, Result, latex_escape, render_sections, render_table

BOOTSTRAP = 10000
BOOTSTRAP_SEED = 0


@dataclass(frozen=True)
class Interval:
    """A measured quantity: mean, 95% interval, how many seeds and units it rests on, per-seed values."""

    mean: float
    lo: float
    hi: float
    seeds: int
    n: int  # paired episodes (success) or seeds (VC)
    per_seed: tuple[float, ...]

    def text(self, digits: int = 1, unit: str = "") -> str:
        if math.isnan(self.lo):
            return f"{self.mean:+.{digits}f}{unit} (one seed: no interval)"
        return f"{self.mean:+.{digits}f}{unit} [{self.lo:+.{digits}f}, {self.hi:+.{digits}f}]"


def _seed_key(r: Result) -> int:
    return -1 if r.seed is None else int(r.seed)


def outcomes(results: list[Result], method: str, rhc: str) -> dict[tuple[int, str, int], float]:
    """(training seed, task, episode seed) -> success (0/1) of one method's runs at one RHC."""
    out = {}
    for r in results:
        if r.method == method and r.rhc == rhc:
            for e in r.episodes_detail:
                out[(_seed_key(r), str(e["task"]), int(e["seed"]))] = float(bool(e["success"]))
    return out


def paired_episodes(x: dict, y: dict) -> dict[int, np.ndarray]:
    """Training seed -> per-episode success of `x` minus `y` ([n] in {-1, 0, 1}) on the (seed, task, episode
    seed) keys both played; x, y: outcomes(). Empty when they share none."""
    keys = sorted(set(x) & set(y))
    return {s: np.array([x[k] - y[k] for k in keys if k[0] == s]) for s in sorted({k[0] for k in keys})}


def two_level_means(per_seed: list[np.ndarray], rng: np.random.Generator, resamples: int = BOOTSTRAP) -> np.ndarray:
    """[resamples] bootstrap means (in %) of per-episode values grouped by training seed: draw the seeds with
    replacement, then each drawn seed's episodes with replacement."""
    picks = rng.integers(0, len(per_seed), size=(resamples, len(per_seed)))
    means = np.zeros(resamples)
    for j in range(len(per_seed)):  # each drawn seed gets its own resample of its episodes
        for i, d in enumerate(per_seed):
            rows = np.flatnonzero(picks[:, j] == i)
            if len(rows):
                means[rows] += d[rng.integers(0, len(d), size=(len(rows), len(d)))].mean(1)
    return means * 100.0 / len(per_seed)


def seed_interval(per_seed: dict[int, np.ndarray], resamples: int = BOOTSTRAP, rng_seed: int = BOOTSTRAP_SEED) -> Interval | None:
    """The mean (in %) of per-episode values grouped by seed with its two-level bootstrap 95% interval."""
    if not per_seed:
        return None
    values = list(per_seed.values())
    lo, hi = np.percentile(two_level_means(values, np.random.default_rng(rng_seed), resamples), [2.5, 97.5])
    total = 100.0 * float(np.mean(np.concatenate(values)))
    n = sum(len(v) for v in values)
    return Interval(total, float(lo), float(hi), len(values), n, tuple(100.0 * float(v.mean()) for v in values))


def paired_difference(
    results: list[Result], a: str, b: str, rhc: str, resamples: int = BOOTSTRAP, rng_seed: int = BOOTSTRAP_SEED
) -> Interval | None:
    """Success of `a` minus `b` in percentage points on their common episodes; None when they share none."""
    return seed_interval(paired_episodes(outcomes(results, a, rhc), outcomes(results, b, rhc)), resamples, rng_seed)


def over_seeds(values: dict[int, float]) -> Interval | None:
    """Mean of one value per seed with Student's t 95% interval (a single seed: the value, no interval)."""
    if not values:
        return None
    v = np.array([values[s] for s in sorted(values)], float)
    mean = float(v.mean())
    if len(v) < 2:
        return Interval(mean, math.nan, math.nan, 1, 1, tuple(v))
    from scipy.stats import t

    half = float(t.ppf(0.975, len(v) - 1) * v.std(ddof=1) / math.sqrt(len(v)))
    return Interval(mean, mean - half, mean + half, len(v), len(v), tuple(v))


def rollout_vc(episode: dict) -> float | None:
    """An episode's visual conditioning: the mean over its policy queries and their action tokens."""
    queries = episode.get("vc") or []
    return float(np.mean(queries)) if queries else None


def vc_by_seed(results: list[Result], method: str, outcome: bool | None = None) -> dict[int, float]:
    """seed -> mean rollout VC of a method's episodes (every RHC), only successes / failures when `outcome`."""
    per: dict[int, list[float]] = {}
    for r in results:
        if r.method != method:
            continue
        for e in r.episodes_detail:
            v = rollout_vc(e)
            if v is not None and (outcome is None or bool(e["success"]) == outcome):
                per.setdefault(_seed_key(r), []).append(v)
    return {s: float(np.mean(v)) for s, v in per.items()}


def vc_success_minus_failure(results: list[Result], method: str) -> Interval | None:
    """Per seed, the mean VC of successful rollouts minus that of failed ones (seeds with both)."""
    ok, bad = vc_by_seed(results, method, True), vc_by_seed(results, method, False)
    return over_seeds({s: ok[s] - bad[s] for s in ok if s in bad})


def vc_method_difference(results: list[Result], a: str, b: str) -> Interval | None:
    """Per seed, mean rollout VC of `a` minus `b` (seeds where both recorded VC)."""
    x, y = vc_by_seed(results, a), vc_by_seed(results, b)
    return over_seeds({s: x[s] - y[s] for s in x if s in y})


def stage_vc(results: list[Result], method: str = "vista") -> dict[str, dict[int, float]]:
    """stage key (stage0, stage1, stage2) -> seed -> the mean of the stage's last VC curve on its fixed frames
    (Stages 0 and 2 on plain frames, Stage 1 on track frames: the paper's Figure 4A)."""
    from vista_exp.report.plots import stage_vc_files

    out: dict[str, dict[int, float]] = {}
    for r, s, v in stage_vc_files([r for r in results if r.method == method]):
        out.setdefault(str(s["stage"]), {})[_seed_key(r)] = float(np.mean(v["curves"][-1]["vc"]))
    return out


def stage_difference(stages: dict[str, dict[int, float]], a: str, b: str) -> Interval | None:
    x, y = stages.get(a, {}), stages.get(b, {})
    return over_seeds({s: x[s] - y[s] for s in x if s in y})


@dataclass(frozen=True)
class Claim:
    """One of the paper's claims, oriented so that a positive measurement agrees with it."""

    text: str
    paper: str  # the paper's number or statement
    paper_effect: float | None  # the paper's effect size in the measured unit, when it gives one
    measured: Interval | None
    unit: str = " pts"
    digits: int = 1


def verdict(claim: Claim) -> str:
    m = claim.measured
    if m is None:
        return "not measured"
    if math.isnan(m.lo):
        return "inconclusive (one seed: no interval)"
    # one training seed: the interval covers the episodes' noise only, not the spread between seeds (which the
    # three-seed rows show to be as large as the effects), so a decided verdict says what it rests on
    caveat = " at one seed (episode noise only)" if m.seeds == 1 else ""
    if m.lo > 0:
        return "reproduced" + caveat
    if m.hi < 0:
        return "not reproduced (the opposite)" + caveat
    if claim.paper_effect is not None and m.hi < claim.paper_effect:
        return f"not reproduced (rules out the paper's {claim.paper_effect:+g})" + caveat
    return "inconclusive"


def variant_label(results: list[Result], base: str, word: str) -> str | None:
    """The label collect/label_variants gave a one-seed variant of `base` whose label names `word`."""
    found = sorted({r.method for r in results if r.method.startswith(f"{base} (") and word in r.method})
    return found[0] if found else None


def claims(results: list[Result]) -> list[Claim]:
    """The paper's claims that the runs present can test (those without the runs they need are left out)."""
    out = []
    for rhc, paper, effect in (
        ("8-4", "+3.1 (LIBERO mean 76.3 -> 79.4; Spatial +5.2)", 3.1),
        ("8-8", "+3.0 (LIBERO mean 70.5 -> 73.5)", 3.0),
    ):
        out.append(Claim(f"VISTA beats OpenVLA-8step, RHC {rhc}", paper, effect, paired_difference(results, "vista", BASELINE, rhc)))
    for a, b in (("vista", "dpo_then_sft"), ("dpo_then_sft", "co_sft")):
        for rhc in ("8-4", "8-8"):
            out.append(
                Claim(
                    f"{a} beats {b} in success, RHC {rhc}",
                    "ordering VISTA > DPO-then-SFT > Co-SFT (Figure 4B, no numbers)",
                    None,
                    paired_difference(results, a, b, rhc),
                )
            )
    for word, paper, effect in (("gamma=0.01", "+4.5 (Spatial: 86 vs 81.5)", 4.5), ("gamma=1", "+1.0 (Spatial: 86 vs 85)", 1.0)):
        label = variant_label(results, "vista", word)
        if label:
            out.append(
                Claim(
                    f"gamma 0.1 beats {word.replace('=', ' ')}, RHC 8-4", paper, effect, paired_difference(results, "vista", label, "8-4")
                )
            )
    label = variant_label(results, "vista", "l2")
    if label:
        out.append(
            Claim(
                "cosine distillation beats L2, RHC 8-4",
                "+0.3 (LIBERO mean 79.4 vs 79.1)",
                0.3,
                paired_difference(results, "vista", label, "8-4"),
            )
        )
    vc = dict(unit="", digits=3)
    for method in (BASELINE, "vista"):
        out.append(
            Claim(
                f"VC: successful rollouts above failed ones ({method})",
                "higher for successes (Figure 3)",
                None,
                vc_success_minus_failure(results, method),
                **vc,
            )
        )
    stages = stage_vc(results)
    for a, b, text in (
        ("stage1", "stage0", "VC: Stage 1 on tracks above Stage 0"),
        ("stage2", "stage0", "VC: Stage 2 above Stage 0"),
        ("stage1", "stage2", "VC: Stage 2 below Stage 1 (slightly)"),
    ):
        out.append(Claim(text, "Figure 4A (no numbers)", None, stage_difference(stages, a, b), **vc))
    for a, b in (("vista", "dpo_then_sft"), ("dpo_then_sft", "co_sft")):
        out.append(
            Claim(
                f"VC in rollouts: {a} above {b}",
                "ordering VISTA > DPO-then-SFT > Co-SFT (Figure 4B)",
                None,
                vc_method_difference(results, a, b),
                **vc,
            )
        )
    return [c for c in out if c.measured is not None]


def questions(results: list[Result]) -> list[tuple[str, Interval]]:
    """The study's own comparisons, with no number in the paper: vision, Stage 1's adapter, tracker quality."""
    out = []
    for rhc in ("8-4", "8-8"):
        d = paired_difference(results, BASELINE, f"{BASELINE} (blind)", rhc)
        if d:
            out.append((f"OpenVLA-8step minus its blind baseline, RHC {rhc}", d))
    for word, text in (
        ("lm_only", "Stage 1 LoRA on all linear layers minus on the LM only"),
        ("sim_oracle", "exact (sim_oracle) tracks minus LK tracks"),
    ):
        label = variant_label(results, "vista", word)
        if label:
            d = (
                paired_difference(results, label, "vista", "8-4")
                if word == "sim_oracle"
                else paired_difference(results, "vista", label, "8-4")
            )
            if d:
                out.append((f"{text}, RHC 8-4", d))
    return out


def _cells(texts: list[str], latex: bool) -> list[str]:
    return [latex_escape(t) for t in texts] if latex else texts


def success_by_seed(results: list[Result], latex: bool = False) -> str | None:
    """method x RHC: success % of each training seed and pooled, for runs that name their seed."""
    seeded = [r for r in results if r.seed is not None]
    seeds = sorted({r.seed for r in seeded})
    if len(seeds) < 2:
        return None
    cells = {}
    for r in seeded:
        k = cells.setdefault((r.method, r.rhc), {})
        a, b = k.get(r.seed, (0, 0))
        k[r.seed] = (a + r.successes, b + r.episodes)
    rows = []
    for method, rhc in sorted(cells, key=lambda c: (c[0] != BASELINE, c[0], c[1])):
        row = cells[(method, rhc)]
        texts = [f"{100 * row[s][0] / row[s][1]:.0f}" if s in row and row[s][1] else "" for s in seeds]
        k, n = sum(v[0] for v in row.values()), sum(v[1] for v in row.values())
        rows.append((method, _cells([rhc, *texts, f"{100 * k / n:.1f} ({k}/{n})"], latex)))
    return render_table(["method", "RHC", *(f"seed {s}" for s in seeds), "pooled"], rows, latex)


def claims_table(found: list[Claim], latex: bool = False) -> str:
    rows = [(c.text, _cells([c.paper, c.measured.text(c.digits, c.unit), str(c.measured.seeds), verdict(c)], latex)) for c in found]
    return render_table(["claim", "the paper", "measured here [95% interval]", "seeds", "verdict at this scale"], rows, latex)


def intervals_table(rows: list[tuple[str, Interval]], unit: str = " pts", latex: bool = False) -> str:
    body = [
        (text, _cells([str(d.seeds), str(d.n), d.text(1, unit), ", ".join(f"{v:+.1f}" for v in d.per_seed)], latex)) for text, d in rows
    ]
    return render_table(["comparison", "seeds", "paired episodes", "difference [95% interval]", "per seed"], body, latex)


def forest_plot(found: list[Claim], extra: list[tuple[str, Interval]], path: Path) -> Path | None:
    """The paired success differences (points) with their 95% intervals; the paper's effect as a cross."""
    from vista_exp.report.plots import _plt, _save

    rows = [(c.text, c.measured, c.paper_effect) for c in found if c.unit == " pts"] + [(t, d, None) for t, d in extra]
    if not rows:
        return None
    plt = _plt()
    fig, ax = plt.subplots(figsize=(8, 0.42 * len(rows) + 1.2))
    for i, (_text, d, paper) in enumerate(reversed(rows)):
        ax.errorbar(d.mean, i, xerr=[[d.mean - d.lo], [d.hi - d.mean]], fmt="o", color="tab:blue", capsize=3)
        if paper is not None:
            ax.plot(paper, i, "x", color="tab:red", ms=8, label="the paper" if not ax.get_legend_handles_labels()[1] else None)
    ax.axvline(0, color="0.4", lw=1)
    ax.set_yticks(range(len(rows)))
    ax.set_yticklabels([f"{t} ({d.seeds} seed{'s' if d.seeds > 1 else ''})" for t, d, _ in reversed(rows)], fontsize=7)
    ax.set_xlabel("success difference (percentage points), paired by seed, task and episode; 95% bootstrap interval")
    if ax.get_legend_handles_labels()[1]:
        ax.legend(fontsize=7, loc="upper left")
    return _save(fig, path)


def study_sections(results: list[Result], out: Path, found: list[Claim]) -> tuple[list[str], list[str], Path | None]:
    """The report's study part (Markdown lines, LaTeX lines) and the forest plot, or nothing when no two
    runs pair up. found: claims(results), which the report also writes into summary.json."""
    extra = questions(results)
    if not found and not extra:
        return [], [], None
    md, tex = render_sections(
        [
            (
                "Success per training seed",
                "success (%) of each seed's runs; pooled over seeds (successes/episodes)",
                lambda latex: success_by_seed(results, latex),
            ),
            (
                "The paper's claims",
                "Success differences in percentage points, paired by seed, task and episode seed "
                "(two-level bootstrap over seeds, then episodes); VC differences per seed with Student's t over seeds. "
                "Reproduced: the interval excludes 0 on the paper's side; not reproduced: it excludes 0 on the other side, "
                "or excludes the paper's effect while covering 0; inconclusive otherwise.",
                lambda latex: claims_table(found, latex) if found else None,
            ),
            ("The study's own comparisons", None, lambda latex: intervals_table(extra, latex=latex) if extra else None),
        ]
    )
    plot = forest_plot(found, extra, out / "forest_plot.png")
    return md, tex, plot
