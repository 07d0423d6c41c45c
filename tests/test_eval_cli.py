"""vista-eval and vista-run around the evaluation runner: an episodes file that survives a kill or a stop,
shards that merge into the whole, and evaluations reused as artifacts by vista-run."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import clis
import pytest
from test_vector_eval import MW

os.environ.setdefault("MUJOCO_GL", "egl")

BIN = Path(sys.executable).parent


def vista_eval(policy, out, *extra):
    return [
        str(BIN / "vista-eval"),
        f"policy={policy}",
        "eval.episodes_per_task=3",
        "eval.max_steps=24",  # 6 queries at 8-4: the smoke policy plays each episode to this budget
        "eval.video=false",
        f"hydra.run.dir={out}",
        *extra,
    ]


def strip_timing(results: dict) -> dict:
    return [{k: v for k, v in e.items() if not k.endswith("_seconds")} for e in results["episodes"]]


def signalled_after(cmd: list[str], episodes: Path, lines: int, sig: int) -> tuple[int, str]:
    """Run cmd, send it `sig` once its episodes file has `lines` lines: (exit code, stderr)."""
    proc = clis.popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline and not (episodes.exists() and episodes.read_text().count("\n") >= lines):
        time.sleep(0.02)
    os.kill(proc.pid, sig)
    _, err = clis.communicate(proc, 120)
    return proc.returncode, err


# two simulator subprocesses: episodes finish two by two (with six they would all end at the same step), so a
# kill lands between them, and a stop has simulator processes to end
SLOTS = "eval.num_envs=2"


@pytest.fixture(scope="module")
def whole(mw_policies, tmp_path_factory) -> Path:
    """The uninterrupted evaluation of the discrete Meta-World policy (6 episodes), which the kill, the stop and
    the shards are compared with."""
    out = tmp_path_factory.mktemp("whole")
    proc = clis.run(vista_eval(mw_policies["discrete"], out, SLOTS), capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return out


@pytest.mark.slow
def test_a_killed_or_stopped_evaluation_resumes_to_the_uninterrupted_results(mw_policies, whole, tmp_path):
    # one run killed after 2 episodes, its re-run stopped by SIGTERM after 1 more, and the third run finishing:
    # each interruption leaves its finished episodes, and each re-run resumes after them
    policy, episodes, kept = mw_policies["discrete"], tmp_path / "cut" / "episodes.jsonl", 0
    for sig, more in ((signal.SIGKILL, 2), (signal.SIGTERM, 1)):
        code, err = signalled_after(vista_eval(policy, tmp_path / "cut", SLOTS), episodes, kept + more, sig)
        before, kept = kept, episodes.read_text().count("\n")
        assert before + more <= kept < 6 and not (tmp_path / "cut" / "results.json").exists()
        if sig == signal.SIGTERM:  # a stop ends the simulator processes first: one line, no worker's traceback
            assert code == 143 and "stopped by SIGTERM: run the same command again" in err and "Traceback" not in err, err
    again = clis.run(vista_eval(policy, tmp_path / "cut", SLOTS), capture_output=True, text=True, timeout=600)
    assert again.returncode == 0 and f"resumed after {kept} finished episode(s)" in again.stdout, again.stderr[-2000:]
    a, b = (json.loads((d / "results.json").read_text()) for d in (whole, tmp_path / "cut"))
    assert strip_timing(a) == strip_timing(b) and a["success_rate"] == b["success_rate"]
    assert episodes.read_text().count("\n") == 6
    other = clis.run(vista_eval(policy, tmp_path / "cut", "eval.execute_horizon=8"), capture_output=True, text=True, timeout=600)
    assert other.returncode == 2 and "another evaluation" in other.stderr  # never mixes settings in one file


@pytest.mark.slow
def test_vista_run_reuses_an_identical_evaluation_and_redoes_a_changed_one(mw_store, tmp_path):
    from vista_exp.pipeline import evaluation_count

    base = [
        str(BIN / "vista-run"),
        "experiment=openvla_8step",
        "profile=smoke",
        "data=metaworld_mt10",
        f"data.path={mw_store}",
        f"data.tasks=[{','.join(MW)}]",
        "data.render_size=32",
        "logger=csv",
        "trainer.progress_bar=none",
        "vc.enabled=false",
        f"pipeline.artifacts={tmp_path}/artifacts",
        "eval.max_steps=30",
    ]
    runs = [
        clis.run([*base, f"hydra.run.dir={tmp_path}/{name}", *extra], capture_output=True, text=True, timeout=600)
        for name, extra in (("a", []), ("b", ["eval.num_envs=1"]), ("c", ["eval.execute_horizon=8"]))
    ]
    assert all(r.returncode == 0 for r in runs), [r.stderr[-1500:] for r in runs]
    assert "evaluation: reused" not in runs[0].stdout and "evaluation: reused" in runs[1].stdout
    assert "evaluation: reused" not in runs[2].stdout and evaluation_count(tmp_path / "artifacts") == 2
    a, b = (json.loads((tmp_path / d / "results.json").read_text()) for d in ("a", "b"))
    assert a["episodes"] == b["episodes"] and b["evaluation_reused"] and (tmp_path / "b" / "results.md").exists()


@pytest.mark.slow
def test_shards_of_an_evaluation_merge_into_the_whole(mw_policies, whole, tmp_path):
    from vista_exp.report.tables import collect

    policies = mw_policies
    for name, extra in (("shards/0", ["eval.shard=0/2"]), ("shards/1", ["eval.shard=1/2"])):
        proc = clis.run(vista_eval(policies["discrete"], tmp_path / name, *extra), capture_output=True, text=True, timeout=600)
        assert proc.returncode == 0, proc.stderr[-2000:]
    parts = [json.loads((tmp_path / "shards" / i / "results.json").read_text()) for i in "01"]
    assert sorted(len(p["episodes"]) for p in parts) == [3, 3]  # 6 episodes, dealt alternately
    [merged] = collect(tmp_path / "shards")
    [complete] = collect(whole)
    assert (merged.successes, merged.episodes, merged.per_task.keys()) == (complete.successes, complete.episodes, complete.per_task.keys())
    strip = lambda rows: sorted((e["task"], e["seed"], e["success"], e["steps"], e["actions"]) for e in rows)  # noqa: E731
    assert strip(merged.episodes_detail) == strip(complete.episodes_detail) and merged.method == "discrete"
    bad = clis.run(vista_eval(policies["discrete"], tmp_path / "bad", "eval.shard=2/2"), capture_output=True, text=True)
    assert bad.returncode == 2 and "no shard 2 among 2" in bad.stderr
