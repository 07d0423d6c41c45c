"""The bad-input suite (`make faults`): every input a user can get wrong, each given to the real command in a
folder of its own, as one table: its exit code (2, or 143 for a stop), its one message, what it left behind,
whether it printed a traceback, whether the user's own files stayed as they were, and whether it hung.

Inputs: every override of tests/test_validate.py's catalogue given to vista-run; a planted last.ckpt whose
pickle would run code; and the hostile inputs of the reliability review: a user's folders where a command
stages or writes, a full disk (the file-size limit `ulimit -f`, and a real ENOSPC on a small tmpfs), a
read-only filesystem, random bytes in a resumed evaluation's log, cut or incomplete snapshots, paths that name
nothing, and a SIGTERM while a stage writes its policy (then a re-run, which must not retrain). The tmpfs
cases need root with the mount capability; elsewhere they are listed as not run.

Usage: MUJOCO_GL=egl python benchmarks/bad_inputs.py
"""

from __future__ import annotations

import os
import random
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

from common import OUT, machine, write_section
from faults import BIN, ENV, TASKS, annotate_args, base_run, demos_args, finish, run_args, start, when_ready


def bad_inputs(root: Path, base: Path) -> list[dict]:
    from test_validate import BAD

    rows = []
    for override in BAD:
        case = root / f"bad{len(rows)}"
        case.mkdir(parents=True, exist_ok=True)
        before = set(case.rglob("*"))
        code, out = finish(run_args(base / "store", case / "artifacts", case / "job", override), case, 300)
        message = next(
            (line for line in out.splitlines() if line.startswith("error:")), out.strip().splitlines()[-1] if out.strip() else ""
        )
        left = sorted(str(p.relative_to(case)) for p in set(case.rglob("*")) - before)
        shown = ", ".join(left[:3]) + (f" and {len(left) - 3} more" if len(left) > 3 else "")
        rows.append(
            {"input": override, "exit": code, "message": message[:140], "leftovers": shown or "none", "traceback": "Traceback" in out}
        )
    return rows


def planted_checkpoint(root: Path, base: Path) -> dict:
    """A Stage 0 killed after its first checkpoint, whose last.ckpt is then replaced by a pickle that would create
    a file when loaded (what anyone who can write a shared artifact folder could plant): the re-run must refuse
    it, and the file must not appear."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
    from test_checkpoint_trust import plant

    root.mkdir(parents=True, exist_ok=True)
    args = run_args(base / "store", root / "artifacts", root / "job")
    proc = start(args, root)
    ready, began = when_ready("stage", root, "stage0"), time.monotonic()
    while not ready() and proc.poll() is None and time.monotonic() - began < 600:
        time.sleep(0.02)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.communicate()
    ckpt, marker = next((root / "artifacts").glob(".stage0-*.staging/checkpoints/last.ckpt")), root / "pwned"
    plant(ckpt, marker)
    before = set(root.rglob("*"))
    code, out = finish(args, root, 300)
    message = next((line for line in out.splitlines() if line.startswith("error:")), out.strip().splitlines()[-1])
    left = sorted(str(p.relative_to(root)) for p in set(root.rglob("*")) - before)
    return {
        "input": "a planted last.ckpt (pickle payload)",
        "exit": code,
        "message": message[:140],
        "leftovers": ", ".join(left[:3]) or "none",
        "traceback": "Traceback" in out,
        "payload ran": marker.exists(),
    }


def user_folder(path: Path) -> Path:
    path.mkdir(parents=True, exist_ok=True)
    (path / "mine.txt").write_text("the user's own notes\n")
    return path


def mounted(path: Path, options: str) -> bool:
    """A tmpfs at `path` (root with the mount capability only): a real ENOSPC or a read-only filesystem."""
    path.mkdir(parents=True, exist_ok=True)
    return subprocess.run(["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(path)], capture_output=True).returncode == 0


def hostile_cases(base: Path) -> list[dict]:
    """The reliability review's inputs. Each: what it is, its arguments (given its own folder), a setup that puts
    the user's files in place (returned: the paths that must stay as they were), a file-size limit in KiB
    (`ulimit -f`, a full disk without root), extra environment, and the exit it must end with."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
    from test_calvin_import import write_calvin
    from test_prismatic import write_snapshot

    store = base / "store"
    policy = next((base / "artifacts").glob("stage0-*/policy"))
    train = ["vista-train", "profile=smoke", "data=metaworld_mt10", f"data.tasks={TASKS}", "data.render_size=64", f"data.path={store}"]
    demos = [a for a in demos_args(Path("st")) if not a.startswith(("data.path", "hydra.run.dir", "demos.workers"))]

    def calvin(root):
        write_calvin(root / "calvin", split="validation")
        return [user_folder(root / ".out.partial")]

    def snapshot(root, cut: bool):
        snap = write_snapshot(root / "snapshot")
        if cut:
            shard = sorted(snap.glob("model-*.safetensors"))[-1]
            shard.write_bytes(shard.read_bytes()[:5000])
        else:
            for f in [*snap.glob("model*"), *snap.glob("tokenizer*")]:
                f.unlink()
        return [snap]

    def random_log(root):
        (root / "job").mkdir()
        (root / "job" / "episodes.jsonl").write_bytes(random.Random(0).randbytes(4000) + b"\n")
        return []

    def no_weights(root):
        shutil.copytree(policy, root / "policy")
        (root / "policy" / "model.safetensors").unlink()
        return [root / "policy"]

    def tmpfs(options):
        def setup(root):
            if not mounted(root / "fs", options):
                raise RuntimeError("cannot mount a tmpfs here (needs root with the mount capability)")
            return []

        return setup

    return [
        {
            "input": "a user's folder .out.partial beside vista-import calvin's out",
            "setup": calvin,
            "args": lambda r: ["vista-import", "calvin", str(r / "calvin"), str(r / "out"), "--split", "validation", "--max-frames", "8"],
        },
        {
            "input": "vista-demos data.path = a user's folder (files, no meta.json)",
            "setup": lambda r: [user_folder(r / "st")],
            "args": lambda r: [*demos, f"data.path={r / 'st'}", f"hydra.run.dir={r / 'log'}"],
        },
        {
            "input": "vista-annotate tracks.path = a user's folder",
            "setup": lambda r: [user_folder(r / "tr")],
            "args": lambda r: [*annotate_args(store), f"tracks.path={r / 'tr'}", f"hydra.run.dir={r / 'log'}"],
        },
        {
            "input": "vista-demos, 1 worker, a full disk (ulimit -f 200)",
            "fsize": 200,
            "args": lambda r: [*demos, "demos.workers=1", f"data.path={r / 'st'}", f"hydra.run.dir={r / 'log'}"],
        },
        {
            "input": "vista-demos, 2 workers, a full disk (ulimit -f 200)",
            "fsize": 200,
            "args": lambda r: [*demos, "demos.workers=2", f"data.path={r / 'st'}", f"hydra.run.dir={r / 'log'}"],
        },
        {
            "input": "vista-train: a SIGTERM whose checkpoint meets a full disk (ulimit -f 50)",
            "fsize": 50,
            "env": {"VISTA_KILL_AT": "sft@3", "VISTA_KILL_SIGNAL": "TERM"},
            "args": lambda r: [*train, f"hydra.run.dir={r / 'run'}"],
        },
        {
            "input": "vista-demos into a full 256 KiB tmpfs (ENOSPC)",
            "setup": tmpfs("size=256k"),
            "args": lambda r: [*demos, f"data.path={r / 'fs' / 'st'}", f"hydra.run.dir={r / 'log'}"],
        },
        {
            "input": "vista-demos into a read-only filesystem",
            "setup": tmpfs("ro,size=64k"),
            "args": lambda r: [*demos, f"data.path={r / 'fs' / 'st'}", f"hydra.run.dir={r / 'log'}"],
        },
        {
            "input": "vista-run hydra.run.dir on a read-only filesystem",
            "setup": tmpfs("ro,size=64k"),
            "args": lambda r: run_args(store, r / "artifacts", r / "fs" / "job"),
        },
        {
            "input": "model.path = a snapshot with a shard cut to 5000 bytes",
            "setup": lambda r: snapshot(r, cut=True),
            "args": lambda r: [*train, "model=prismatic_tiny", f"model.path={r / 'snapshot'}", f"hydra.run.dir={r / 'run'}"],
        },
        {
            "input": "model.path = a snapshot without weights or tokenizer",
            "setup": lambda r: snapshot(r, cut=False),
            "args": lambda r: [*train, "model=prismatic_tiny", f"model.path={r / 'snapshot'}", f"hydra.run.dir={r / 'run'}"],
        },
        {
            "input": "vista-train model=openvla_7b model.path=/no/such/folder",
            "args": lambda r: [*train, "model=openvla_7b", "model.path=/no/such/folder", f"hydra.run.dir={r / 'run'}"],
        },
        {
            "input": "vista-eval policy=/no/such/folder eval=libero",
            "args": lambda r: ["vista-eval", "policy=/no/such/folder", "eval=libero", f"hydra.run.dir={r / 'job'}"],
        },
        {
            "input": "vista-eval policy = a policy folder without model.safetensors",
            "setup": no_weights,
            "args": lambda r: ["vista-eval", f"policy={r / 'policy'}", f"hydra.run.dir={r / 'job'}"],
        },
        {
            "input": "a resumed evaluation whose episodes.jsonl is random bytes",
            "setup": random_log,
            "args": lambda r: [
                "vista-eval",
                f"policy={policy}",
                "eval.episodes_per_task=1",
                "eval.max_steps=20",
                f"hydra.run.dir={r / 'job'}",
            ],
        },
        {
            "input": "vista-train: a SIGTERM while the policy is written (then a re-run)",
            "exit": 143,
            "env": {"VISTA_KILL_AT": "sft@6:policy", "VISTA_KILL_SIGNAL": "TERM"},
            "args": lambda r: [*train, f"hydra.run.dir={r / 'run'}"],
        },
    ]


def hostile_inputs(base: Path, root: Path) -> list[dict]:
    """Each hostile case in its own folder: exit, the one message, what it left, tracebacks, whether the user's
    files stayed as they were, and whether it hung (10 minutes)."""
    import resource

    rows = []
    for n, case in enumerate(hostile_cases(base)):
        folder = root / f"case{n}"
        folder.mkdir(parents=True)
        try:
            kept = case.get("setup", lambda r: [])(folder)
        except RuntimeError as err:
            rows.append(
                {
                    "input": case["input"],
                    "exit": "-",
                    "message": f"not run: {err}",
                    "leftovers": "-",
                    "traceback": False,
                    "intact": True,
                    "hung": False,
                    "skipped": True,
                }
            )
            continue
        before_files = {str(p): p.read_bytes() for k in kept for p in [k, *k.rglob("*")] if p.is_file()}
        before = set(folder.rglob("*"))
        limit = case.get("fsize")
        proc = subprocess.Popen(
            [str(BIN / case["args"](folder)[0]), *case["args"](folder)[1:]],
            cwd=folder,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            env={**ENV, **case.get("env", {})},
            start_new_session=True,
            preexec_fn=(lambda: resource.setrlimit(resource.RLIMIT_FSIZE, (limit * 1024, resource.RLIM_INFINITY))) if limit else None,
        )
        try:
            out, _ = proc.communicate(timeout=600)
            hung = False
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            out, _ = proc.communicate()
            hung = True
        message = next((line for line in out.splitlines() if line.startswith("error:") or "stopped by SIGTERM" in line), "")
        rerun = ""
        if case.get("exit") == 143:  # a stop, not an error: its re-run must finish without retraining
            code, again = finish(case["args"](folder), folder, 600)
            step = re.search(r"resumed at step (\d+)", again)
            rerun = f"; re-run: exit {code}, resumed at step {step.group(1) if step else '?'}"
        left = sorted(str(p.relative_to(folder)) for p in set(folder.rglob("*")) - before)
        intact = all(Path(f).is_file() and Path(f).read_bytes() == b for f, b in before_files.items())
        if (folder / "fs").is_dir():
            subprocess.run(["umount", str(folder / "fs")], capture_output=True)
        shown = ", ".join(left[:3]) + (f" and {len(left) - 3} more" if len(left) > 3 else "")
        rows.append(
            {
                "input": case["input"],
                "exit": proc.returncode,
                "message": (message[:150] + rerun),
                "leftovers": (shown or "none") if case.get("exit") != 143 else "the job folder with its checkpoint (by design)",
                "traceback": "Traceback" in out,
                "intact": intact,
                "hung": hung,
                "skipped": False,
                "expected": case.get("exit", 2),
            }
        )
        print(rows[-1], flush=True)
    return rows


def table_of(rows: list[dict], keys: list[str]) -> list[str]:
    lines = ["| " + " | ".join(keys) + " |", "|" + "---|" * len(keys)]
    return lines + ["| " + " | ".join(str(r[k]).replace("|", "\\|") for k in keys) + " |" for r in rows]


def hostile_summary(bad: list[dict], hostile: list[dict]) -> str:
    ran = [r for r in hostile if not r["skipped"]]
    clean = [r for r in ran if r["exit"] == r["expected"] and r["message"] and not r["traceback"] and r["intact"] and not r["hung"]]
    tracebacks = sum(r["traceback"] for r in bad) + sum(r["traceback"] for r in ran)
    return (
        f"Hostile inputs (a user's folders, a full disk, a read-only filesystem, random bytes, SIGTERM around a save, "
        f"paths that name nothing): {len(clean)}/{len(ran)} end as they must (exit 2, or 143 for a stop, with one message); "
        f"{len(hostile) - len(ran)} not run here. With the bad inputs above, {len(bad) + len(ran)} bad inputs in all: "
        f"{tracebacks} tracebacks, {sum(r['exit'] == 0 for r in bad + ran)} silent successes, {sum(r['hung'] for r in ran)} hangs, "
        f"{sum(not r['intact'] for r in ran)} folders taken over or files lost."
    )


def main() -> None:
    root = OUT / "bad_inputs"
    shutil.rmtree(root, ignore_errors=True)
    started = time.perf_counter()
    base = base_run(root / "base")
    bad = bad_inputs(root / "bad", base) + [planted_checkpoint(root / "planted", base)]
    hostile = hostile_inputs(base, root / "hostile")
    keys = ["input", "exit", "message", "leftovers", "traceback"]
    write_section(
        "bad_inputs",
        "\n".join(
            [
                "## Bad inputs (`MUJOCO_GL=egl python benchmarks/bad_inputs.py`)\n",
                f"{machine()}; {(time.perf_counter() - started) / 60:.0f} minutes. {hostile_summary(bad, hostile)} "
                f"The planted checkpoint's payload ran: {bad[-1]['payload ran']}.\n",
                "### The validation catalogue and a planted checkpoint, given to vista-run\n",
                *table_of(bad, keys),
                "",
                "### The hostile inputs\n",
                *table_of(hostile, [*keys, "intact", "hung"]),
            ]
        )
        + "\n",
    )


if __name__ == "__main__":
    main()
