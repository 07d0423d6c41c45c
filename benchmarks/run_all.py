"""`make bench`: run every benchmark script here and gather their tables into results.md.

`python benchmarks/run_all.py stage_steps oft_latency` re-runs only the named scripts and gathers the
sections every script last wrote (benchmarks/out/<name>.md)."""

from __future__ import annotations

import datetime
import re
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent


def previous_sections(results: Path) -> dict[str, str]:
    """The sections of an existing results.md, by the script their heading names (`benchmarks/<name>.py`)."""
    found: dict[str, str] = {}
    if results.exists():
        for part in results.read_text().split("\n## ")[1:]:
            match = re.search(r"benchmarks/(\w+)\.py", part.splitlines()[0])
            if match:
                found[match.group(1)] = "## " + part.rstrip("\n") + "\n"
    return found


def main() -> None:
    scripts = sorted(p for p in HERE.glob("*.py") if p.name not in {"run_all.py", "common.py"})
    only = set(sys.argv[1:])
    unknown = only - {p.stem for p in scripts}
    if unknown:
        sys.exit(f"no benchmark named {', '.join(sorted(unknown))}; choose from {', '.join(p.stem for p in scripts)}")
    sections, failed = [], []
    previous = previous_sections(HERE / "results.md")
    for script in scripts:
        section = HERE / "out" / f"{script.stem}.md"
        if not only or script.stem in only:
            print(f"== {script.name}", flush=True)
            if subprocess.run([sys.executable, str(script)], cwd=HERE).returncode:
                failed.append(script.name)
                continue
        if section.exists():
            sections.append(section.read_text())
        elif script.stem in previous:  # not run here and no fresh output (a new checkout): keep the last figures
            sections.append(previous[script.stem])
    stamp = datetime.datetime.now().isoformat(timespec="minutes")
    # the command that wrote this file: a subset run keeps the other sections' figures from their own last run
    command = " ".join(["python benchmarks/run_all.py", *sorted(only)])
    text = (
        f"# Benchmarks\n\nWritten by `{command}` on {stamp} (`make bench` runs every script; a section not re-run keeps "
        "its last figures). Ratios compare against a naive baseline timed in the same run.\n\n"
    )
    tmp = HERE / ".results.md.tmp"
    tmp.write_text(text + "\n".join(sections))
    tmp.replace(HERE / "results.md")
    if failed:
        sys.exit(f"benchmarks failed: {', '.join(failed)}")


if __name__ == "__main__":
    main()
