"""Numbers recorded once, on a tree known to be right, and checked by every later run on the same kind of
machine: a change that must not move any number (a refactor) is held to them exactly."""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import pytest


def machine_kind() -> str:
    """Floating-point results are exact on one kind of machine only: the CPU model and instruction-set flags (the
    BLAS kernels are picked by them, and each sums in its own order) and torch's version."""
    import platform

    import torch

    info = Path("/proc/cpuinfo").read_text() if Path("/proc/cpuinfo").exists() else ""
    fields = {key.strip(): value.strip() for key, _, value in (line.partition(":") for line in info.splitlines())}
    model = fields.get("model name", platform.processor())
    flags = hashlib.sha256(" ".join(sorted(fields.get("flags", "").split())).encode()).hexdigest()[:8]
    return f"{platform.machine()} {model} (flags {flags}) {torch.backends.cpu.get_cpu_capability()} torch {torch.__version__}"


def same_as_recorded(fixture: Path, found: dict) -> None:
    """found against fixture[machine_kind()]; VISTA_RECORD_DIGESTS=1 records it instead (once, before a change
    that must not move any number). A kind recorded before a part was added is checked on the parts it has."""
    from vista_exp.fileio import write_json

    recorded = json.loads(fixture.read_text()) if fixture.exists() else {}
    kind = machine_kind()
    if os.environ.get("VISTA_RECORD_DIGESTS") == "1":
        write_json(fixture, {**recorded, kind: {**recorded.get(kind, {}), **found}})
        return
    if kind not in recorded:
        pytest.skip(f"no digests recorded in {fixture.name} for {kind!r} (VISTA_RECORD_DIGESTS=1 records them on a tree known to be right)")
    assert {k: found[k] for k in recorded[kind]} == recorded[kind]
