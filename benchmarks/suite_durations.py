"""The test suite's time, before and after a change, from two JUnit XML reports
(`pytest --junitxml=FILE`; a test's time there is its setup, call and teardown together, so the first user
of a session fixture carries that fixture's build).

    python benchmarks/suite_durations.py before.xml after.xml [--slowest 40] [--file-seconds tests/file_seconds.json]

Prints markdown: the whole suite, each test file, and the slowest tests of the first report beside their
time in the second (a test merged into another or renamed shows as absent). --file-seconds writes the
second report's seconds per test file, which tests/conftest.py orders the files by (the longest first, so
the two workers end together)."""

from __future__ import annotations

import argparse
import xml.etree.ElementTree as ET
from collections import defaultdict
from pathlib import Path

from vista_exp.fileio import write_json


def durations(report: Path) -> dict[str, float]:
    """test id (file::name[param]) -> seconds, for every test case in the report."""
    out = {}
    for case in ET.parse(report).getroot().iter("testcase"):
        module = case.get("classname", "").replace(".", "/")
        out[f"{module}.py::{case.get('name')}"] = float(case.get("time", 0.0))
    return out


def per_file(times: dict[str, float]) -> dict[str, float]:
    files: dict[str, float] = defaultdict(float)
    for test, seconds in times.items():
        files[test.split("::")[0]] += seconds
    return files


def minutes(seconds: float | None) -> str:
    return "absent" if seconds is None else f"{seconds / 60:.1f} min"


def table(before: dict[str, float], after: dict[str, float], slowest: int) -> str:
    lines = [
        "| | before | after |",
        "|---|---:|---:|",
        f"| whole suite ({len(before)} / {len(after)} tests) | {minutes(sum(before.values()))} | {minutes(sum(after.values()))} |",
        "",
        "| test file | before (s) | after (s) |",
        "|---|---:|---:|",
    ]
    files_before, files_after = per_file(before), per_file(after)
    for name in sorted(set(files_before) | set(files_after), key=lambda n: -files_before.get(n, 0.0)):
        lines.append(f"| {name} | {files_before.get(name, 0.0):.0f} | {files_after.get(name, 0.0):.0f} |")
    lines += ["", f"| the {slowest} slowest tests before | before (s) | after (s) |", "|---|---:|---:|"]
    for test, seconds in sorted(before.items(), key=lambda kv: -kv[1])[:slowest]:
        now = after.get(test)
        lines.append(f"| {test} | {seconds:.1f} | {'absent' if now is None else f'{now:.1f}'} |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("before", type=Path, help="JUnit XML of the suite before the change")
    parser.add_argument("after", type=Path, help="JUnit XML of the suite after it")
    parser.add_argument("--slowest", type=int, default=40, help="how many of the slowest tests to list")
    parser.add_argument("--file-seconds", type=Path, help="write the second report's seconds per test file here (JSON)")
    args = parser.parse_args()
    for report in (args.before, args.after):
        if not report.is_file():
            parser.error(f"no JUnit report at {report}: write one with `pytest --junitxml={report}`")
    try:
        before, after = durations(args.before), durations(args.after)
    except ET.ParseError as err:
        parser.error(f"a report is not JUnit XML ({err}): pass the files `pytest --junitxml=FILE` writes")
    print(table(before, after, args.slowest))
    if args.file_seconds:
        write_json(args.file_seconds, {name: round(total) for name, total in sorted(per_file(after).items())})


if __name__ == "__main__":
    main()
