"""`vista-report <run or multirun folder> [--out DIR]`: report.md, report.tex and summary.json from every
results.json below it. `vista-report --compare LABEL=PATH LABEL=PATH ... --out DIR`: comparison.md, one study
design from several starting points side by side (PATH: a summary.json, the folder holding one, or a runs
folder)."""

from __future__ import annotations

import argparse
from pathlib import Path

from vista_exp.errors import VistaError, exit_on_user_error
from vista_exp.fileio import atomic_path
from vista_exp.report import plots
from vista_exp.report.tables import (
    collect,
    gamma_table,
    libero_table,
    method_table_latex,
    method_table_markdown,
    render_sections,
    rhc_table,
)


def write_report(root: str | Path, out: str | Path | None = None) -> Path:
    """report.md, report.tex and the PNG figures for every vista-run result below `root`."""
    from vista_exp.report.chains import chain_sections, collect_chains
    from vista_exp.report.compare import SUMMARY_NAME, write_summary
    from vista_exp.report.study import claims, study_sections

    results, chains = collect(root, required=False), collect_chains(root)
    if not results and not chains:
        raise VistaError(f"no results.json below '{root}'", "run `vista-run ...` or `vista-eval ...` (each writes results.json)")
    out = Path(out or root)
    suites = sorted({r.suite for r in results} | {c.benchmark for c in chains})
    md = [f"# Results: {', '.join(suites)}", ""]
    tex = []
    if results:
        md += [
            f"{len(results)} evaluated jobs under `{root}`. Success rate in %, (difference to OpenVLA-8step).",
            "",
            "## Methods by receding horizon control",
            "",
            "[Wilson 95% interval] (successes/episodes)",
            "",
            method_table_markdown(results),
            "",
        ]
        tex += ["% Methods by receding horizon control", method_table_latex(results), ""]
    paper_md, paper_tex = render_sections(
        [
            ("LIBERO (RHC 8-4)", None, lambda latex: libero_table(results, "8-4", latex)),
            ("LIBERO (RHC 8-8)", None, lambda latex: libero_table(results, "8-8", latex)),
            ("Plan-execute horizon", None, lambda latex: rhc_table(results, latex)),
            ("Distillation weight gamma", None, lambda latex: gamma_table(results, latex)),
        ]
    )
    found = claims(results) if results else []  # the tables and summary.json share one computation (10,000 resamples each)
    study_md, study_tex, forest = study_sections(results, out, found) if results else ([], [], None)
    chain_md, chain_tex = render_sections(chain_sections(chains))
    md += paper_md + study_md + chain_md
    tex += paper_tex + study_tex + chain_tex
    if not any(c.benchmark == "calvin" for c in chains):
        md += [
            "## CALVIN ABC->D",
            "",
            "No CALVIN results here (eval=calvin needs calvin_env and the dataset: see experiments/calvin_table).",
            "",
        ]
    figures = (
        [
            plots.success_rates(results, out / "success_rates.png"),
            plots.vc_per_token(results, out / "vc_per_token.png"),
            plots.vc_success_failure(results, out / "vc_success_failure.png"),
            plots.vc_per_stage(results, out / "vc_per_stage.png"),
        ]
        if results
        else []
    )
    if figures:
        md += ["## Figures", ""] + [f"![{f.stem}]({f.name})" for f in figures + [forest] if f is not None]
    missing = [name for name, f in zip(("success rates", "VC per token", "VC success vs failure", "VC per stage"), figures) if f is None]
    if missing:
        md += [
            "",
            f"Not drawn for lack of data: {', '.join(missing)} (VC in rollouts needs eval.record_vc=true; "
            "per-stage VC needs vc.enabled=true in training).",
        ]
    text = "\n".join(md) + "\n"
    with atomic_path(out / "report.md") as tmp:
        tmp.write_text(text)
    with atomic_path(out / "report.tex") as tmp:
        tmp.write_text("\n".join(tex) + "\n")
    if results:
        write_summary(results, found, out / SUMMARY_NAME)
    print(text)
    return out / "report.md"


@exit_on_user_error
def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="vista-report", description=__doc__)
    parser.add_argument("root", nargs="?", help="a vista-run job folder or multirun folder")
    parser.add_argument("--out", default=None, help="where the report goes (default: the folder itself; with --compare: required)")
    parser.add_argument("--compare", nargs="+", metavar="LABEL=PATH", help="studies to put side by side (summary.json or runs folder)")
    args = parser.parse_args(argv)
    if args.compare:
        from vista_exp.report.compare import parse_pairs, write_comparison

        if args.root or not args.out:
            parser.error("--compare takes no run folder and needs --out DIR (where comparison.md goes)")
        write_comparison(parse_pairs(args.compare), Path(args.out))
    elif args.root:
        write_report(args.root, args.out)
    else:
        parser.error("pass a run folder, or --compare LABEL=PATH ... --out DIR")


if __name__ == "__main__":
    main()
