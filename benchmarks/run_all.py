"""`make bench`: run every benchmark script here and gather their tables into results.md."""

from __future__ import annotations

import datetime
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent


def main() -> None:
    scripts = sorted(p for p in HERE.glob("*.py") if p.name not in {"run_all.py", "common.py"})
    sections, failed = [], []
    for script in scripts:
        print(f"== {script.name}", flush=True)
        proc = subprocess.run([sys.executable, str(script)], cwd=HERE)
        if proc.returncode:
            failed.append(script.name)
            continue
        sections.append((HERE / "out" / f"{script.stem}.md").read_text())
    stamp = datetime.datetime.now().isoformat(timespec="minutes")
    text = f"# Benchmarks\n\nWritten by `make bench` on {stamp}. Ratios compare against a naive baseline timed in the same run.\n\n"
    tmp = HERE / ".results.md.tmp"
    tmp.write_text(text + "\n".join(sections))
    tmp.replace(HERE / "results.md")
    if failed:
        sys.exit(f"benchmarks failed: {', '.join(failed)}")


if __name__ == "__main__":
    main()
