"""Helpers shared by the benchmark scripts: timing, a benchmark store, markdown output."""

from __future__ import annotations

import platform
import sys
import time
from pathlib import Path

import torch

OUT = Path(__file__).resolve().parent / "out"
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))


def bench_store(n_episodes: int = 64, image_size: int = 64) -> Path:
    from vista_exp.data.synthetic import write_synthetic_store

    path = OUT / f"store_{n_episodes}x{image_size}"
    if not (path / "stats.json").exists():
        write_synthetic_store(path, n_episodes=n_episodes, image_size=image_size, seed=0)
    return path


def tiny_stage0(size: int, *overrides: str):
    """(cfg, vla, datamodule): the cpu profile's tiny Stage 0 model at `size` px over 16 generated episodes, seeded."""
    from vista_exp.data.synthetic import write_synthetic_store
    from vista_exp.train import setup

    torch.set_num_threads(2)
    store = OUT / f"store_16x{size}"
    if not (store / "stats.json").exists():
        write_synthetic_store(store, n_episodes=16, image_size=size, seed=0)
    cfg = compose("profile=cpu", "logger=csv", f"data.path={store}", f"model.image_size={size}", *overrides)
    torch.manual_seed(0)
    vla, dm, _ = setup(cfg)
    dm.setup()
    return cfg, vla, dm


def compose(*overrides: str, command: str = "train"):
    """conf/<command>.yaml (train: vista-train's one stage; run: vista-run's stage0..2) with the overrides."""
    from conftest import compose_named

    return compose_named(command, *overrides, f"output_dir={OUT / 'run'}")


def best_of(fn, repeats: int = 3) -> float:
    """Seconds of the fastest of `repeats` timed calls of fn(), after one untimed call."""
    fn()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return min(times)


def param_bytes(*modules) -> int:
    """Bytes of the modules' parameters."""
    return sum(p.numel() * p.element_size() for module in modules for p in module.parameters())


def rate(fn, n: int, warmup: int = 2) -> float:
    """Calls per second of fn() over n timed calls after `warmup` untimed ones."""
    for _ in range(warmup):
        fn()
    start = time.perf_counter()
    for _ in range(n):
        fn()
    return n / (time.perf_counter() - start)


def cpu_name() -> str:
    """The CPU's model name and vector extension (speeds differ a lot between machines of the same core count)."""
    try:
        name = next(
            line.split(":", 1)[1].strip() for line in Path("/proc/cpuinfo").read_text().splitlines() if line.startswith("model name")
        )
    except (OSError, StopIteration):
        name = platform.processor() or platform.machine()
    return f"{name} ({torch.backends.cpu.get_cpu_capability()})"


def machine() -> str:
    return f"{cpu_name()}, {torch.get_num_threads()} torch threads, torch {torch.__version__}"


def write_section(name: str, markdown: str) -> None:
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / f"{name}.md").write_text(markdown)
    print(markdown)
