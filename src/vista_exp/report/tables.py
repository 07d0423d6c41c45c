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
LIBERO_COLUMNS = {"libero_spatial": "Spatial", "libero_object": "Object", "libero_goal": "Goal", "libero_10": "Long"}


@dataclass(frozen=True)
class Result:
    """One evaluated job: method name, settings and success."""

    folder: str
    method: str
    suite: str
    rhc: str  # "8-4": plan H, execute 4
    gamma: float | None
    distill_loss: str | None
    head: str
    successes: int
    episodes: int
    success_rate: float
    ci95: tuple[float, float]
    per_task: dict
    horizon: int = 8
    episodes_detail: tuple = ()  # per episode: task, seed, success, steps, vc (per query, [M] each) or None
    stages: tuple = ()  # the pipeline's artifacts: ({"stage", "name", "artifact", ...}, ...)
    seed: int | None = None  # the training seed (initialisation and data order); None for a plain vista-eval
    tracker: str | None = None  # the tracks a track stage read (lk, sim_oracle, ...); None without one
    stage1_lora: str | None = None  # Stage 1's adapter targets (all_linear, lm_only); None without Stage 1
    blind: bool = False  # the blind baseline's episodes (image replaced by a blank frame)


def merge_shards(found: list[tuple[Path, dict]]) -> list[tuple[Path, dict]]:
    """results.json files of the shards of one evaluation (eval.shard=i/n, the same evaluation_key) as one
    result over all their episodes; the per-task and overall rates are recomputed from the episodes."""
    from vista_exp.eval.results import EpisodeResult, summarize

    whole, groups = [], {}
    for path, r in found:
        if r.get("shard") and r.get("evaluation_key"):
            groups.setdefault((r["evaluation_key"], r.get("rhc")), []).append((path, r))
        else:
            whole.append((path, r))
    fields = set(EpisodeResult.__dataclass_fields__)
    for (_, _), parts in groups.items():
        shards = sorted({r["shard"] for _, r in parts})
        n = int(shards[0].split("/")[1])
        if len(shards) < n:
            print(f"note: {len(shards)} of {n} shards of the evaluation in {parts[0][0].parent} are here; merged what there is")
        episodes = {(e["blind"], e["task"], e["seed"]): e for _, r in parts for e in r.get("episodes", [])}
        main = summarize([EpisodeResult(**{k: v for k, v in e.items() if k in fields}) for e in episodes.values() if not e["blind"]])
        merged = dict(parts[0][1])
        merged.update(
            {
                "success_rate": main["success_rate"],
                "ci95": main["ci95"],
                "per_task": main["per_task"],
                "episodes": list(episodes.values()),
                "shard": f"{len(shards)} of {n} merged",
            }
        )
        merged.pop("variants", None)
        whole.append((parts[0][0], merged))
    return whole


def collect(root: str | os.PathLike, required: bool = True) -> list[Result]:
    """Every episode evaluation's results.json below `root`: vista-run jobs (with their method settings) and plain
    vista-eval folders (named by their policy folder), shards of one evaluation merged. Chain evaluations are
    report/chains.py's. required: none found is an error."""
    root = Path(root)
    if not root.exists():
        raise VistaError(f"no run folder at '{root}'", "pass the folder of a vista-run job or multirun (hydra.sweep.dir)")
    # evaluation artifacts (<artifacts>/eval-*/, with a COMPLETE marker) are reported through the jobs that used them
    found = [(path, read_json(path)) for path in sorted(root.rglob("results.json")) if not (path.parent / "COMPLETE").exists()]
    results = []
    for path, r in merge_shards([(p, r) for p, r in found if "per_task" in r and r.get("protocol") != "chains"]):
        p = r.get("pipeline")
        # a plain vista-eval folder: the method is its policy's folder (…/<name>/policy -> <name>)
        s = p["settings"] if p else {"experiment": Path(str(r.get("policy", "policy"))).parent.name or "policy"}
        variants = r.get("variants") or {"policy": r}
        for name, variant in variants.items():
            blind = name != "policy"
            per_task = variant.get("per_task", r["per_task"])
            n = sum(t["episodes"] for t in per_task.values())
            k = sum(t["successes"] for t in per_task.values())
            method = s.get("experiment") or "run"
            results.append(
                Result(
                    str(path.parent),
                    f"{method} (blind)" if blind else method,
                    r["suite"],
                    r["rhc"],
                    s.get("gamma"),
                    s.get("distill_loss"),
                    s.get("head", "discrete"),
                    k,
                    n,
                    float(variant["success_rate"]),
                    tuple(variant["ci95"]),
                    per_task,
                    int(r.get("horizon", 8)),
                    tuple(e for e in r.get("episodes", []) if bool(e.get("blind")) == blind),
                    tuple((p or {}).get("stages", [])),
                    s.get("seed"),
                    s.get("tracker"),
                    s.get("stage1_lora"),
                    blind,
                )
            )
    if not results and required:
        raise VistaError(f"no results.json below '{root}'", "run `vista-run ...` or `vista-eval ...` (each writes results.json)")
    return label_variants(results)


LABELLED = (
    ("gamma", lambda v: f"gamma={v:g}"),
    ("distill_loss", str),
    ("head", str),
    ("tracker", str),
    ("stage1_lora", lambda v: f"stage1 {v}"),
)


def label_variants(results: list[Result]) -> list[Result]:
    """Within one method, name the settings that differ between jobs (a gamma or loss sweep) in its label. A
    value held by more jobs than any other (a study's main runs, repeated over seeds and RHC settings) stays
    unnamed, so `vista` is the main runs and `vista (gamma=0.01)` the one-seed ablation beside them."""
    import dataclasses
    from collections import Counter

    out = []
    for r in results:
        same = [x for x in results if x.method == r.method]
        parts = []
        for key, fmt in LABELLED:
            counts = Counter(getattr(x, key) for x in same).most_common()
            if len(counts) < 2:
                continue
            modal = counts[0][0] if counts[0][1] > counts[1][1] else object()
            value = getattr(r, key)
            if value != modal and value is not None:
                parts.append(fmt(value))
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


LATEX_SPECIAL = {
    "\\": r"\textbackslash{}",
    "&": r"\&",
    "%": r"\%",
    "$": r"\$",
    "#": r"\#",
    "_": r"\_",
    "{": r"\{",
    "}": r"\}",
    "~": r"\textasciitilde{}",
    "^": r"\textasciicircum{}",
}


def latex_escape(text: str) -> str:
    """Text as LaTeX prints it literally: each of LaTeX's ten special characters escaped (run and task
    names come from users: `my_run#2 (50%)` must not break the table)."""
    return "".join(LATEX_SPECIAL.get(ch, ch) for ch in str(text))


def method_table_latex(results: list[Result]) -> str:
    methods, rhcs, cells = method_by_rhc(results)
    lines = [
        r"\begin{tabular}{l" + "c" * len(rhcs) + "}",
        r"\toprule",
        "Method & " + " & ".join(f"RHC {h}" for h in rhcs) + r" \\",
        r"\midrule",
    ]
    for m in methods:
        row = []
        for h in rhcs:
            rate, base = _rate(cells.get((m, h))), _rate(cells.get((BASELINE, h)))
            cell = "" if rate is None else f"{rate:.1f}"
            if rate is not None and m != BASELINE and base is not None:
                cell += f" ({rate - base:+.1f})"
            row.append(cell)
        lines.append(latex_escape(m) + " & " + " & ".join(row) + r" \\")
    lines += [r"\bottomrule", r"\end{tabular}"]
    return "\n".join(lines)


def _cell(rows: list[Result]) -> tuple[int, int] | None:
    return _pool(rows) if rows else None


def _fmt(rate: float | None, base: float | None) -> str:
    """ "84.8 (+5.2)": success % and, when a baseline is given, the difference to it."""
    if rate is None:
        return ""
    return f"{rate:.1f}" + (f" ({rate - base:+.1f})" if base is not None else "")


def libero_rows(results: list[Result], rhc: str) -> tuple[list[str], list[str], dict]:
    """The LIBERO table at one RHC: methods x (suites present, Mean) -> success %."""
    libero = [r for r in results if r.suite in LIBERO_COLUMNS and r.rhc == rhc]
    suites = [s for s in LIBERO_COLUMNS if any(r.suite == s for r in libero)]
    methods = sorted({r.method for r in libero}, key=lambda m: (m != BASELINE, m))
    table = {}
    for m in methods:
        rates = [_rate(_cell([r for r in libero if r.method == m and r.suite == s])) for s in suites]
        table[m] = rates + [float(sum(rates) / len(rates)) if rates and None not in rates else None]
    return methods, [LIBERO_COLUMNS[s] for s in suites] + ["Mean"], table


def libero_table(results: list[Result], rhc: str = "8-4", latex: bool = False) -> str | None:
    """Spatial / Object / Goal / Long / Mean, with deltas against OpenVLA-8step (the paper's LIBERO table)."""
    methods, columns, table = libero_rows(results, rhc)
    if not methods:
        return None
    base = table.get(BASELINE)
    rows = []
    for m in methods:
        cells = [_fmt(v, None if base is None or m == BASELINE else base[i]) for i, v in enumerate(table[m])]
        rows.append((m, cells))
    return render_table(["Method", *columns], rows, latex)


def rhc_table(results: list[Result], latex: bool = False) -> str | None:
    """Method x plan-execute horizon over the LIBERO suites (the appendix's RHC table)."""
    lines = []
    rhcs = sorted({r.rhc for r in results if r.suite in LIBERO_COLUMNS}, key=lambda x: [-int(v) for v in x.split("-")])
    for h in rhcs:
        methods, columns, table = libero_rows(results, h)
        base = table.get(BASELINE)
        for m in methods:
            cells = [_fmt(v, None if base is None or m == BASELINE else base[i]) for i, v in enumerate(table[m])]
            lines.append((m, [h, *cells]))
    if not lines:
        return None
    return render_table(["Method", "Plan-Execute", *columns], lines, latex)


GAMMA_HELD = tuple(key for key, _ in LABELLED if key != "gamma")  # what a gamma comparison holds fixed


def gamma_table(results: list[Result], latex: bool = False) -> str | None:
    """Plan-execute horizon x gamma for the VISTA runs of one suite (the appendix's gamma table).

    A row compares runs that differ in gamma alone: one row per suite, RHC setting and combination of the other
    settings (named in the row when they vary: a gamma x loss sweep has a cosine and an L2 row), kept when it
    has two gammas or more. A row's cells use only the training seeds every gamma of the row has: a study's
    gamma 0.1 runs over three seeds sit beside one-seed ablations, and pooling them would compare seeds as
    much as gammas."""
    vista = [r for r in results if r.gamma is not None and r.method.startswith("vista")]
    varying = [k for k in GAMMA_HELD if len({getattr(r, k) for r in vista}) > 1]
    groups: dict[tuple, list[Result]] = {}
    for r in vista:
        groups.setdefault((r.suite, r.rhc, tuple(getattr(r, k) for k in varying)), []).append(r)
    gammas = sorted({r.gamma for rows in groups.values() if len({r.gamma for r in rows}) > 1 for r in rows})
    if len(gammas) < 2:
        return None
    lines = []
    order = sorted(groups, key=lambda g: (g[0], [-int(v) for v in g[1].split("-")], [str(v) for v in g[2]]))
    for suite, h, held in order:
        rows = groups[(suite, h, held)]
        seed_sets = [{r.seed for r in rows if r.gamma == g} for g in sorted({r.gamma for r in rows})]
        if len(seed_sets) < 2:
            continue
        if None not in set().union(*seed_sets):
            common = set.intersection(*seed_sets)
            rows = [r for r in rows if r.seed in common]
        cells = [_fmt(_rate(_cell([r for r in rows if r.gamma == g])), None) for g in gammas]
        lines.append((", ".join([f"{suite} {h}", *map(str, held)]), cells))
    return render_table(["Suite, Plan-Execute", *[f"gamma={g:g}" for g in gammas]], lines, latex)


def render_table(header: list[str], rows: list[tuple[str, list[str]]], latex: bool) -> str:
    if latex:
        out = [
            r"\begin{tabular}{l" + "c" * (len(header) - 1) + "}",
            r"\toprule",
            " & ".join(map(latex_escape, header)) + r" \\",
            r"\midrule",
        ]
        out += [latex_escape(name) + " & " + " & ".join(cells) + r" \\" for name, cells in rows]
        return "\n".join(out + [r"\bottomrule", r"\end{tabular}"])
    out = ["| " + " | ".join(header) + " |", "|---" * len(header) + "|"]
    out += [f"| {name} | " + " | ".join(cells) + " |" for name, cells in rows]
    return "\n".join(out)


def render_sections(sections) -> tuple[list[str], list[str]]:
    """[(title, caption or None, table(latex: bool) -> str or None)] -> (Markdown lines, LaTeX lines).

    A section whose table comes out empty is left out of both; the caption goes to Markdown only (LaTeX
    gets the title as a comment above its tabular, for the paper's own caption).
    """
    md, tex = [], []
    for title, caption, table in sections:
        text = table(False)
        if text:
            md += [f"## {title}", ""] + ([caption, ""] if caption else []) + [text, ""]
            tex += [f"% {title}", table(True), ""]
    return md, tex
