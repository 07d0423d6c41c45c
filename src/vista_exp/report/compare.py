"""One study design from several starting points, side by side (from scratch, fine-tuned from a prior, ...).

A study's summary (summary.json, which vista-report writes beside report.md) keeps what a comparison needs
once the run folders are gone: the claims with their verdicts, every episode's outcome by method, RHC and
training seed, and each seed's visual conditioning on the fixed frames. `vista-report --compare
LABEL=PATH ...` reads summaries (or run folders) and writes comparison.md:
- the paper's claims with one column per starting point, each as its own study measured and judged it;
- the premise: how the baseline's success, its gap to the blind baseline, VISTA's margin, the
  distillation's own part and the fixed-frame VC move from the first starting point to each other one.

Two studies are independent runs (seed 0 of one has nothing to do with seed 0 of the other), so a
difference between starting points resamples each study's seeds, then their episodes, on its own (the
two-level bootstrap of report/study.py, once per study) and takes the difference of the two draws. A VC
difference is Welch's t over the two studies' seeds.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from vista_exp.errors import VistaError
from vista_exp.fileio import atomic_path, read_json
from vista_exp.report.study import (
    BOOTSTRAP,
    BOOTSTRAP_SEED,
    Claim,
    Interval,
    claims,
    outcomes,
    over_seeds,
    paired_episodes,
    seed_interval,
    stage_vc,
    two_level_means,
    verdict,
)
from vista_exp.report.tables import BASELINE, Result, render_table

SUMMARY_FORMAT = 1
SUMMARY_NAME = "summary.json"
BLIND = f"{BASELINE} (blind)"


@dataclass(frozen=True)
class Summary:
    """What one study measured. outcomes: (method, rhc) -> {(training seed, task, episode seed): 0. or 1.};
    stage_vc: method -> stage key (stage0, stage1, stage2) -> {training seed: mean VC of the final curve}."""

    jobs: int
    claims: tuple[dict, ...]  # {text, paper, measured (Interval fields; NaN as null), verdict, unit, digits}
    outcomes: dict
    stage_vc: dict


def _interval_json(iv: Interval) -> dict:
    return {k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in asdict(iv).items()}


def _interval(d: dict) -> Interval:
    return Interval(**{k: (math.nan if v is None else v) for k, v in d.items() if k != "per_seed"}, per_seed=tuple(d["per_seed"]))


def summarize(results: list[Result], found: list[Claim]) -> dict:
    """The JSON form of a study's Summary, from its collected results and their claims(results)."""
    rows = []
    for method in sorted({r.method for r in results}):
        for rhc in sorted({r.rhc for r in results if r.method == method}):
            rows += [[method, rhc, s, t, e, v] for (s, t, e), v in sorted(outcomes(results, method, rhc).items())]
    vc = {m: {stage: {str(s): v for s, v in seeds.items()} for stage, seeds in stage_vc(results, m).items()} for m in (BASELINE, "vista")}
    return {
        "format": SUMMARY_FORMAT,
        "jobs": len(results),
        "claims": [
            {
                "text": c.text,
                "paper": c.paper,
                "measured": _interval_json(c.measured),
                "verdict": verdict(c),
                "unit": c.unit,
                "digits": c.digits,
            }
            for c in found
        ],
        "outcomes": rows,  # [method, rhc, training seed, task, episode seed, success]
        "stage_vc": {m: stages for m, stages in vc.items() if stages},
    }


def write_summary(results: list[Result], found: list[Claim], path: Path) -> Path:
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(summarize(results, found), separators=(",", ":")) + "\n")
    return path


def load_summary(path: str | Path) -> Summary:
    """A study's Summary from its summary.json, a folder holding one, or a run folder (summarised here)."""
    from vista_exp.report.tables import collect

    path = Path(path)
    file = path / SUMMARY_NAME if path.is_dir() else path
    if path.is_dir() and not file.exists():
        results = collect(path)
        return _parse(summarize(results, claims(results)), path)
    return _parse(read_json(file, fix="run `vista-report <runs folder>` again (it writes summary.json beside report.md)"), file)


def _parse(d: dict, where: Path) -> Summary:
    if d.get("format") != SUMMARY_FORMAT:
        raise VistaError(
            f"'{where}' is not a study summary of format {SUMMARY_FORMAT} (found {d.get('format')!r})",
            "run `vista-report <runs folder>` with this version (it writes summary.json)",
        )
    out: dict = {}
    for method, rhc, seed, task, episode, value in d["outcomes"]:
        out.setdefault((method, rhc), {})[(int(seed), str(task), int(episode))] = float(value)
    vc = {
        m: {stage: {int(s): float(v) for s, v in seeds.items()} for stage, seeds in stages.items()} for m, stages in d["stage_vc"].items()
    }
    return Summary(int(d["jobs"]), tuple(d["claims"]), out, vc)


def _success(summary: Summary, method: str, rhc: str) -> dict[int, np.ndarray]:
    """Training seed -> the method's per-episode successes at one RHC (empty when it did not run)."""
    x = summary.outcomes.get((method, rhc), {})
    return {s: np.array([v for k, v in sorted(x.items()) if k[0] == s]) for s in sorted({k[0] for k in x})}


def _paired(summary: Summary, a: str, b: str, rhc: str) -> dict[int, np.ndarray]:
    return paired_episodes(summary.outcomes.get((a, rhc), {}), summary.outcomes.get((b, rhc), {}))


# (row, kind, how each study measures it). kind: rate (a success rate), pts (a paired success difference),
# vc (one VC value per seed); rate and pts rows give per-seed arrays of per-episode values.
PREMISE = [
    *[(f"OpenVLA-8step success, RHC {h}", "rate", lambda s, h=h: _success(s, BASELINE, h)) for h in ("8-4", "8-8")],
    *[(f"OpenVLA-8step minus its blind baseline, RHC {h}", "pts", lambda s, h=h: _paired(s, BASELINE, BLIND, h)) for h in ("8-4", "8-8")],
    *[(f"VISTA minus OpenVLA-8step, RHC {h}", "pts", lambda s, h=h: _paired(s, "vista", BASELINE, h)) for h in ("8-4", "8-8")],
    *[
        (f"VISTA minus DPO-then-SFT (the distillation's own part), RHC {h}", "pts", lambda s, h=h: _paired(s, "vista", "dpo_then_sft", h))
        for h in ("8-4", "8-8")
    ],
    ("VC on the fixed frames, Stage 0 (OpenVLA-8step)", "vc", lambda s: s.stage_vc.get(BASELINE, {}).get("stage0", {})),
    ("VC on the fixed frames, Stage 2 (VISTA)", "vc", lambda s: s.stage_vc.get("vista", {}).get("stage2", {})),
]


def measure(values: dict, kind: str) -> Interval | None:
    """One study's value of a premise row of `kind`: a two-level bootstrap over per-episode arrays (rate, pts),
    or Student's t over one value per seed (vc)."""
    if not values:
        return None
    return over_seeds(values) if kind == "vc" else seed_interval(values)


def difference(x: dict, y: dict, kind: str, rng: np.random.Generator, resamples: int = BOOTSTRAP) -> Interval | None:
    """`x` minus `y` for two independent studies' values of one premise row of `kind`, with its 95% interval."""
    if not x or not y:
        return None
    if kind != "vc":
        draws = two_level_means(list(x.values()), rng, resamples) - two_level_means(list(y.values()), rng, resamples)
        lo, hi = np.percentile(draws, [2.5, 97.5])
        mean = 100.0 * (np.mean(np.concatenate(list(x.values()))) - np.mean(np.concatenate(list(y.values()))))
        return Interval(float(mean), float(lo), float(hi), min(len(x), len(y)), sum(map(len, x.values())) + sum(map(len, y.values())), ())
    return welch(list(x.values()), list(y.values()))


def welch(x: list[float], y: list[float]) -> Interval:
    """mean(x) - mean(y) with Welch's t 95% interval (none when either side has a single value)."""
    from scipy.stats import ttest_ind

    mean = float(np.mean(x) - np.mean(y))
    lo = hi = math.nan
    if len(x) > 1 and len(y) > 1:
        lo, hi = (float(v) for v in ttest_ind(x, y, equal_var=False).confidence_interval())
    return Interval(mean, lo, hi, min(len(x), len(y)), len(x) + len(y), ())


def reading(d: Interval) -> str:
    if math.isnan(d.lo):
        return "no interval"
    return "higher" if d.lo > 0 else "lower" if d.hi < 0 else "not separated"


def _value_text(iv: Interval | None, kind: str) -> str:
    """A study's value: a success rate (%), a success difference (signed points) or a VC (3 digits)."""
    if iv is None:
        return "not run"
    if kind == "pts":
        return iv.text(1, " pts")
    digits, unit = (3, "") if kind == "vc" else (1, "%")
    if math.isnan(iv.lo):
        return f"{iv.mean:.{digits}f}{unit} (one seed)"
    return f"{iv.mean:.{digits}f}{unit} [{iv.lo:.{digits}f}, {iv.hi:.{digits}f}]"


def claims_side_by_side(studies: list[tuple[str, Summary]]) -> str:
    """Every claim any study measured, one column per study: its measurement and its own verdict."""
    # in the order of the study that measured the most (the report's order), then any the others add
    fullest = sorted(studies, key=lambda study: -len(study[1].claims))
    texts = list(dict.fromkeys(c["text"] for _, s in fullest for c in s.claims))
    rows = []
    for text in texts:
        paper = next(c["paper"] for _, s in studies for c in s.claims if c["text"] == text)
        cells = [paper]
        for _, s in studies:
            c = next((c for c in s.claims if c["text"] == text), None)
            if c is None:
                cells.append("not run")
                continue
            iv = _interval(c["measured"])
            cells.append(f"{iv.text(c['digits'], c['unit'])} ({iv.seeds} seed{'s' * (iv.seeds > 1)}): {c['verdict']}")
        rows.append((text, cells))
    return render_table(["claim", "the paper", *(label for label, _ in studies)], rows, latex=False)


def premise_side_by_side(studies: list[tuple[str, Summary]], rng_seed: int = BOOTSTRAP_SEED) -> str:
    """The premise's rows: each study's value, then each later study minus the first with its interval."""
    rng = np.random.default_rng(rng_seed)
    ref_label, others = studies[0][0], studies[1:]
    rows = []
    for text, kind, values in PREMISE:
        per = [values(s) for _, s in studies]
        if not any(per):
            continue
        cells = [_value_text(measure(v, kind), kind) for v in per]
        for v in per[1:]:
            d = difference(v, per[0], kind, rng)
            cells.append("not run" if d is None else f"{d.text(3, '') if kind == 'vc' else d.text(1, ' pts')}: {reading(d)}")
        rows.append((text, cells))
    header = ["quantity", *(label for label, _ in studies), *(f"{label} minus {ref_label}" for label, _ in others)]
    return render_table(header, rows, latex=False)


def comparison_markdown(studies: list[tuple[str, Summary]]) -> str:
    if len(studies) < 2:
        raise VistaError("a comparison needs at least two studies", "pass two or more LABEL=PATH (summary.json or runs folder)")
    jobs = ", ".join(f"{label}: {s.jobs} jobs" for label, s in studies)
    return "\n".join(
        [
            "# One study design from several starting points",
            "",
            f"{jobs}.",
            "",
            "## The paper's claims, side by side",
            "",
            "Each column is that study's own measurement [95% interval] and verdict (report.md of each); "
            "'not run': the study has not run the jobs the claim needs.",
            "",
            claims_side_by_side(studies),
            "",
            "## The premise, side by side",
            "",
            "Success in % of the 20 x 2 episodes per seed (two-level bootstrap over seeds, then episodes); differences in "
            "points, paired within a study. VC: one value per seed, Student's t within a study. Between studies, "
            "the two are independent: each study is resampled on its own (success) or Welch's t is taken (VC). "
            "higher / lower: the interval excludes 0; not separated: it covers 0.",
            "",
            premise_side_by_side(studies),
            "",
        ]
    )


def parse_pairs(pairs: list[str]) -> list[tuple[str, Path]]:
    out = []
    for p in pairs:
        label, sep, path = p.partition("=")
        if not sep or not label or not path:
            raise VistaError(
                f"'{p}' is not LABEL=PATH", "name each study: --compare 'from scratch=outputs/study/runs' 'from the prior=...'"
            )
        out.append((label, Path(path)))
    return out


def write_comparison(pairs: list[tuple[str, Path]], out: Path) -> Path:
    for _, p in pairs:
        if not p.exists():
            raise VistaError(f"no study at '{p}'", "pass a summary.json, the folder that holds one, or a runs folder")
    text = comparison_markdown([(label, load_summary(p)) for label, p in pairs])
    out.mkdir(parents=True, exist_ok=True)
    with atomic_path(out / "comparison.md") as tmp:
        tmp.write_text(text)
    print(text)
    return out / "comparison.md"
