"""A failed command removes only what it created, and an error or a death in a worker process ends the
command at once with a message (no hang, no temporary left behind)."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import clis
import h5py
import pytest

from vista_exp.errors import VistaError
from vista_exp.fileio import atomic_path
from vista_exp.outputs import Snapshot
from vista_exp.workers import map_in_workers

BIN = Path(sys.executable).parent
ENV = {**os.environ, "WANDB_MODE": "offline"}


def tree(root: Path) -> list[str]:
    return sorted(p.relative_to(root).as_posix() for p in root.rglob("*"))


def command(tmp_path, name, *overrides, env=None, timeout=120):
    start = time.monotonic()
    proc = clis.run(
        [str(BIN / name), *overrides], cwd=tmp_path, capture_output=True, text=True, timeout=timeout, env={**ENV, **(env or {})}
    )
    return proc, time.monotonic() - start


# --- the snapshot rule ---------------------------------------------------------------------------------


def test_undo_in_an_existing_folder_removes_only_new_entries(tmp_path):
    user = tmp_path / "user"
    (user / "old").mkdir(parents=True)
    (user / "notes.txt").write_text("mine")
    snap = Snapshot.take(user)
    (user / ".hydra").mkdir()
    (user / "old" / "new.txt").write_text("x")
    (user / "train.log").write_text("x")
    removed = snap.undo()
    assert sorted(p.name for p in removed) == [".hydra", "train.log"]
    assert tree(user) == ["notes.txt", "old", "old/new.txt"]  # inside an old folder: only its own undo removes it
    assert snap.undo("old") == [user / "old" / "new.txt"] and tree(user) == ["notes.txt", "old"]


def test_undo_of_a_new_folder_removes_it_and_the_parents_it_created(tmp_path):
    (tmp_path / "keep").mkdir()
    snap = Snapshot.take(tmp_path / "keep" / "date" / "time")
    (tmp_path / "keep" / "date" / "time" / ".hydra").mkdir(parents=True)
    snap.undo()
    assert tree(tmp_path) == ["keep"]


def test_undo_keeps_a_new_parent_that_another_job_filled(tmp_path):
    snap = Snapshot.take(tmp_path / "date" / "a")
    (tmp_path / "date" / "a").mkdir(parents=True)
    (tmp_path / "date" / "b").mkdir()
    snap.undo()
    assert tree(tmp_path) == ["date", "date/b"]


# --- commands: the job folder ----------------------------------------------------------------------------


@pytest.mark.slow
def test_a_user_error_keeps_an_existing_run_folder_and_its_files(tmp_path):
    user = tmp_path / "mine"
    user.mkdir()
    (user / "notes.txt").write_text("keep me")
    proc, _ = command(tmp_path, "vista-train", "profile=smoke", f"data.path={tmp_path / 'absent'}", f"hydra.run.dir={user}")
    assert proc.returncode == 2 and "does not exist" in proc.stderr and "Traceback" not in proc.stderr
    assert tree(user) == ["notes.txt"] and (user / "notes.txt").read_text() == "keep me"


@pytest.mark.slow
def test_a_user_error_leaves_nothing_of_a_new_run_folder_or_the_default_layout(tmp_path):
    proc, _ = command(
        tmp_path, "vista-train", "profile=smoke", f"data.path={tmp_path / 'absent'}", f"hydra.run.dir={tmp_path / 'new' / 'deep' / 'run'}"
    )
    assert proc.returncode == 2
    (tmp_path / "outputs").mkdir()  # the default layout outputs/<date>/<time>, its root already there
    proc, _ = command(tmp_path, "vista-train", "profile=smoke", f"data.path={tmp_path / 'absent'}")
    assert proc.returncode == 2
    assert tree(tmp_path) == ["outputs"]


@pytest.mark.slow
def test_a_user_error_in_a_multirun_leaves_no_sweep_folder(tmp_path, store_path):
    proc, _ = command(
        tmp_path,
        "vista-train",
        "-m",
        "profile=smoke",
        f"data.path={tmp_path / 'absent'}",
        "stage.lr=1e-3,1e-4",
        f"hydra.sweep.dir={tmp_path / 'sweeps' / 's1'}",
    )
    assert proc.returncode == 2 and "does not exist" in proc.stderr
    assert tree(tmp_path) == []


# --- worker pools ------------------------------------------------------------------------------------------


def write_then_die(job):
    """A worker that leaves a half-written atomic temporary and is killed (SIGKILL) or fails (a VistaError)."""
    folder, how = job
    if how == "fine":
        return "ok"
    with atomic_path(Path(folder) / "shard.hdf5") as tmp:
        tmp.write_bytes(b"half")
        if how == "kill":
            os.kill(os.getpid(), signal.SIGKILL)
        time.sleep(60)  # the sibling's failure must stop this worker, not its end


@pytest.mark.parametrize("workers", [2, 3])
def test_a_killed_worker_ends_the_pool_with_its_signal_and_no_temporary(tmp_path, workers):
    (tmp_path / "mine.tmp").write_text("not a temporary of this run")
    (tmp_path / ".old.x.tmp").write_text("a temporary from before this run")
    start = time.monotonic()
    with pytest.raises(VistaError, match="a worker process died \\(killed by signal SIGKILL\\) while running a test job"):
        list(map_in_workers(write_then_die, [(str(tmp_path), "kill"), (str(tmp_path), "sleep")], workers, "test job", [tmp_path]))
    assert time.monotonic() - start < 30
    assert sorted(p.name for p in tmp_path.iterdir()) == [".old.x.tmp", "mine.tmp"]


def raise_user_error(job):
    if job == "bad":
        raise VistaError("a problem only the worker sees", "fix it there")
    time.sleep(60)


def test_a_worker_error_keeps_its_message_and_stops_the_others(tmp_path):
    start = time.monotonic()
    with pytest.raises(VistaError, match="a problem only the worker sees") as err:
        list(map_in_workers(raise_user_error, ["slow", "bad"], 2, "test job"))
    assert err.value.fix == "fix it there" and time.monotonic() - start < 30


def test_workers_of_a_parent_killed_with_sigkill_exit_and_release_its_output(tmp_path):
    """SIGKILL reaches no handler: the workers must notice the parent is gone by themselves, or they wait for
    work forever and keep the command's stdout open (a caller reading it to the end hangs)."""
    import psutil

    script = "import time\nfrom vista_exp.workers import map_in_workers\nprint(list(map_in_workers(time.sleep, [120, 120], 2, 'sleep')))\n"
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, env=ENV)
    parent = psutil.Process(proc.pid)
    deadline = time.monotonic() + 60
    while len([c for c in parent.children() if "spawn_main" in " ".join(c.cmdline())]) < 2 and time.monotonic() < deadline:
        time.sleep(0.1)
    workers = [c for c in parent.children(recursive=True) if "spawn_main" in " ".join(c.cmdline())]
    assert len(workers) == 2
    time.sleep(1.0)  # the workers have started their jobs
    proc.kill()
    start = time.monotonic()
    proc.communicate(timeout=30)  # returns once no process holds the pipe
    gone, alive = psutil.wait_procs(workers, timeout=10)
    assert not alive and time.monotonic() - start < 15


def test_one_worker_runs_in_process():
    assert list(map_in_workers(write_then_die, [("", "fine")] * 3, 1, "test job")) == ["ok"] * 3


def test_the_writers_worker_jobs_start_without_torch():
    # a spawned worker imports its job's module afresh: torch alone is 1.5-2.5 s of each worker's start
    code = "import sys, vista_exp.demos, vista_exp.tracking.annotate; print(sorted(m for m in ('torch', 'lightning') if m in sys.modules))"
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0 and done.stdout.strip() == "[]", done.stdout + done.stderr[-2000:]


DEMOS = ["data.tasks=[reach-v3,drawer-close-v3]", "data.render_size=32", "demos.per_task=2", "demos.block=1"]


@pytest.mark.slow
@pytest.mark.parametrize("workers", [1, 2])
def test_demos_worker_error_ends_within_seconds(tmp_path, workers):
    # the parent never starts a simulator: the backend is first checked inside a worker
    proc, seconds = command(
        tmp_path,
        "vista-demos",
        *DEMOS,
        f"demos.workers={workers}",
        f"data.path={tmp_path / 'store'}",
        f"hydra.run.dir={tmp_path / 'log'}",
        env={"MUJOCO_GL": "glx"},
        timeout=60,
    )
    assert proc.returncode == 2 and "MUJOCO_GL='glx' is not an offscreen rendering backend" in proc.stderr, proc.stderr[-2000:]
    assert "Traceback" not in proc.stderr and seconds < 45
    assert tree(tmp_path) == []  # neither the store nor the log folder this command created


@pytest.mark.slow
def test_demos_worker_killed_by_a_file_size_limit_leaves_no_temporary(tmp_path):
    # a shard larger than the limit, written in a worker: one message (HDF5 meeting the error itself segfaults)
    def limit():
        import resource

        resource.setrlimit(resource.RLIMIT_FSIZE, (200 * 1024, 200 * 1024))

    start = time.monotonic()
    proc = clis.run(
        [
            str(BIN / "vista-demos"),
            *DEMOS[:1],
            "data.render_size=64",
            "demos.per_task=2",
            "demos.block=2",
            "demos.workers=2",
            f"data.path={tmp_path / 'store'}",
            f"hydra.run.dir={tmp_path / 'log'}",
        ],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=120,
        env={**ENV, "MUJOCO_GL": "egl"},
        preexec_fn=limit,
    )
    assert proc.returncode == 2 and time.monotonic() - start < 100, proc.stderr[-2000:]
    errors = [line for line in proc.stderr.splitlines() if line.startswith("error:")]
    assert len(errors) == 1 and "the file-size limit was reached" in errors[0] and "Traceback" not in proc.stderr, proc.stderr[-2000:]
    assert not list(tmp_path.rglob("*.tmp")) and not (tmp_path / "store").exists()


def damaged_store(tmp_path, store_path) -> Path:
    import shutil

    root = tmp_path / "damaged"
    shutil.copytree(store_path, root)
    with h5py.File(next(root.glob("*.hdf5")), "r+") as f:  # one episode loses its images; its actions stay
        del f["data/demo_3/obs/image"]
    return root


@pytest.mark.slow
@pytest.mark.parametrize("workers", [1, 2])
def test_annotate_worker_error_ends_within_seconds(tmp_path, store_path, workers):
    root = damaged_store(tmp_path, store_path)
    proc, seconds = command(
        tmp_path,
        "vista-annotate",
        "data=synthetic",
        f"data.path={root}",
        f"tracks.workers={workers}",
        f"tracks.path={tmp_path / 'tracks'}",
        "tracks.segment_length=8",
        "tracks.segment_stride=4",
        f"hydra.run.dir={tmp_path / 'log'}",
        timeout=120,
    )
    assert proc.returncode == 2 and "demo_3" in proc.stderr and "has no readable 'image' images" in proc.stderr, proc.stderr[-2000:]
    assert "Traceback" not in proc.stderr and seconds < 60
    assert not (tmp_path / "log").exists() and not list(tmp_path.rglob("*.tmp"))
    # the episodes tracked before the failure are kept for a re-run; a store with none of them is removed
    assert not (tmp_path / "tracks").exists() or list((tmp_path / "tracks" / "episodes").glob("*.npz"))


def test_processes_spawned_with_main_hidden_do_not_import_the_commands_main(tmp_path):
    """A spawned child imports the parent's __main__ first; for vista-run that is torch and Lightning. Under
    main_module_hidden it does not, and __main__ is whole again afterwards."""
    script = tmp_path / "parent.py"
    marker = tmp_path / "imported"
    script.write_text(
        "import multiprocessing as mp, pathlib, sys\n"
        f"pathlib.Path({str(marker)!r}).open('a').write('x')\n"  # runs once per import of this file
        "from vista_exp.workers import main_module_hidden\n"
        "if __name__ == '__main__':\n"
        "    ctx = mp.get_context('spawn')\n"
        "    for hide in (False, True):\n"
        "        with (main_module_hidden() if hide else __import__('contextlib').nullcontext()):\n"
        "            p = ctx.Process(target=print, args=('child',))\n"
        "            p.start()\n"
        "        p.join()\n"
        "    main = sys.modules['__main__']\n"
        "    print(main.__file__ == __file__, main.__spec__ is None)\n"
    )
    proc = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert marker.read_text() == "xx"  # the parent, then the unhidden child only
    assert proc.stdout.split()[-2:] == ["True", "True"]
