"""`vista-report <run or multirun folder> [--out DIR]`: report.md and report.tex from every results.json below it."""

from __future__ import annotations

import argparse
from pathlib import Path

from vista_exp.errors import exit_on_user_error
from vista_exp.fileio import atomic_path
from vista_exp.report.tables import collect, method_table_latex, method_table_markdown


def write_report(root: str | Path, out: str | Path | None = None) -> Path:
    results = collect(root)
    out = Path(out or root)
    suites = sorted({r.suite for r in results})
    md = (f"# Results: {', '.join(suites)}\n\n{len(results)} evaluated jobs under `{root}`. Success rate in %, "
          "[Wilson 95% interval], (successes/episodes), (difference to OpenVLA-8step).\n\n"
          f"## Methods by receding horizon control\n\n{method_table_markdown(results)}\n")
    with atomic_path(out / "report.md") as tmp:
        tmp.write_text(md)
    with atomic_path(out / "report.tex") as tmp:
        tmp.write_text(method_table_latex(results) + "\n")
    print(md)
    return out / "report.md"


@exit_on_user_error
def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="vista-report", description=__doc__)
    parser.add_argument("root", help="a vista-run job folder or multirun folder")
    parser.add_argument("--out", default=None, help="where report.md / report.tex go (default: the folder itself)")
    args = parser.parse_args(argv)
    write_report(args.root, args.out)


if __name__ == "__main__":
    main()
