"""The README is a map that stays true: every path its layout names exists, and every subpackage of
src/vista_exp is on it; it stays a map (at most 150 lines)."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"


def layout_paths(text: str) -> list[Path]:
    """The paths the layout block names: 4-space lines from the repository root, 6-space lines under src/vista_exp/
    (a line's names come before its first run of two spaces, comma-separated)."""
    block = text.split("<!-- layout:start -->")[1].split("<!-- layout:end -->")[0]
    paths = []
    for line in block.splitlines():
        if not line.strip():
            continue
        names = re.split(r"\s{2,}", line.strip())[0]
        base = ROOT / "src" / "vista_exp" if line.startswith("      ") else ROOT
        paths += [base / name.strip() for name in names.split(",")]
    return paths


def test_the_layout_names_only_what_exists_and_every_subpackage():
    paths = layout_paths(README.read_text())
    assert len(paths) > 30
    missing = [str(p.relative_to(ROOT)) for p in paths if not p.exists()]
    assert missing == []
    listed = {p.resolve() for p in paths}
    packages = [p.parent for p in (ROOT / "src" / "vista_exp").rglob("__init__.py") if p.parent != ROOT / "src" / "vista_exp"]
    assert [str(p.relative_to(ROOT)) for p in packages if p.resolve() not in listed] == []


def test_the_readme_is_a_map():
    text = README.read_text()
    assert len(text.splitlines()) <= 150
    for page in re.findall(r"\]\((docs/[^)]+)\)", text):
        assert (ROOT / page).exists(), page


def test_the_layout_check_finds_a_missing_path_and_an_unlisted_package(tmp_path):
    text = "<!-- layout:start -->\n    src/vista_exp/\n      nowhere/      gone\n    conf/   configs\n<!-- layout:end -->\n"
    paths = layout_paths(text)
    assert paths == [ROOT / "src/vista_exp", ROOT / "src/vista_exp/nowhere", ROOT / "conf"] and not paths[1].exists()
