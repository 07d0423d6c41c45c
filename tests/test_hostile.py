"""What a hostile but honest user tries: folders that are theirs, a full disk, a read-only filesystem, files of
random bytes, a SIGTERM while a stage writes its policy, paths that name nothing. Each gets one message, a
non-zero exit and nothing left behind; the user's own files are never touched."""

from __future__ import annotations

import errno
import json
import os
import resource
import shutil
import subprocess
import sys
from pathlib import Path

import clis
import numpy as np
import pytest
from test_calvin_import import write_calvin
from test_validate import composed

from vista_exp.errors import DiskFull, VistaError, full_disk_error
from vista_exp.fileio import append_jsonl, read_jsonl

BIN = Path(sys.executable).parent


def tree(root: Path) -> dict[str, bytes]:
    """Every file under root with its bytes (what a command must leave as it was)."""
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def user_folder(path: Path) -> Path:
    path.mkdir(parents=True)
    (path / "mine.txt").write_text("the user's own notes\n")
    return path


# --- folders that are the user's -----------------------------------------------------------------------------


def test_a_users_folder_named_like_an_imports_staging_folder_is_refused_and_left_alone(tmp_path):
    from vista_exp.data.importers.calvin import import_calvin

    src = write_calvin(tmp_path / "calvin", split="validation")
    mine = user_folder(tmp_path / ".out.partial")
    before = tree(tmp_path / ".out.partial")
    with pytest.raises(VistaError, match=r"\.out\.partial' exists but is not a cut-off import"):
        import_calvin(src, tmp_path / "out", split="validation", max_frames=8, progress=False)
    assert tree(mine) == before and not (tmp_path / "out").exists()
    (mine / "mine.txt").unlink()  # an empty folder of that name is not ours either: ours appears with meta.json
    with pytest.raises(VistaError, match="not a cut-off import"):
        import_calvin(src, tmp_path / "out", split="validation", max_frames=8, progress=False)
    mine.rmdir()
    import_calvin(src, tmp_path / "out", split="validation", max_frames=8, progress=False)
    assert (tmp_path / "out" / "meta.json").exists()


def test_a_store_or_track_store_is_never_written_into_a_users_folder(store_path, tmp_path):
    from vista_exp.data.store import create_store
    from vista_exp.tracking.annotate import open_output

    mine = user_folder(tmp_path / "notes")
    before = tree(mine)
    with pytest.raises(VistaError, match="holds files but not the meta.json .* episode store"):
        create_store(mine, action_dim=7, cameras=["image"])
    with pytest.raises(VistaError, match="holds files but not the meta.json .* track store"):
        open_output(mine, {"format": "vista-tracks", "tracker": {}, "settings": {}, "camera": None})
    (mine / "meta.json").write_text('{"format": "someone-elses"}')  # a meta.json, but not ours
    with pytest.raises(VistaError, match="someone else's folder"):
        create_store(mine, action_dim=7, cameras=["image"])
    (mine / "meta.json").unlink()
    assert tree(mine) == before
    empty = tmp_path / "empty"
    empty.mkdir()  # a folder the user made for the store is used
    assert (create_store(empty, action_dim=7, cameras=["image"]) / "meta.json").exists()
    fresh = create_store(tmp_path / "a" / "b", action_dim=7, cameras=["image"])
    assert sorted(p.name for p in fresh.parent.iterdir()) == ["b"]  # appeared whole, with its marker


@pytest.mark.slow
def test_vista_demos_into_a_users_folder_exits_2_and_changes_nothing(tmp_path):
    mine = user_folder(tmp_path / "st")
    before = tree(mine)
    proc = clis.run(
        [str(BIN / "vista-demos"), "data=metaworld_mt10", "data.tasks=[reach-v3]", "demos.per_task=1", f"data.path={mine}"]
        + [f"hydra.run.dir={tmp_path / 'log'}"],
        capture_output=True,
        text=True,
        timeout=300,
        env={**os.environ, "MUJOCO_GL": "egl"},
    )
    assert proc.returncode == 2, proc.stderr[-2000:]
    assert "someone else's folder" in proc.stderr and "Traceback" not in proc.stderr
    assert tree(mine) == before and not (tmp_path / "log").exists()


# --- a full disk ---------------------------------------------------------------------------------------------


def limited(kib: int):
    """preexec_fn: the file-size limit (`ulimit -f`), which stands in for a full disk."""
    return lambda: resource.setrlimit(resource.RLIMIT_FSIZE, (kib * 1024, resource.RLIM_INFINITY))


@pytest.mark.slow
def test_a_full_disk_while_demonstrations_are_written_is_one_message_and_leaves_nothing(tmp_path):
    """HDF5 meeting a failed write itself ends in a segmentation fault (exit 139) with a temporary left."""
    proc = clis.run(
        [str(BIN / "vista-demos"), "data=metaworld_mt10", "data.tasks=[drawer-close-v3]", "data.render_size=64"]
        + ["demos.per_task=2", "demos.block=2", "demos.workers=1", f"data.path={tmp_path / 'st'}", f"hydra.run.dir={tmp_path / 'log'}"],
        capture_output=True,
        text=True,
        timeout=300,
        env={**os.environ, "MUJOCO_GL": "egl"},
        preexec_fn=limited(200),
    )
    assert proc.returncode == 2, proc.stderr[-2000:]
    errors = [line for line in proc.stderr.splitlines() if line.startswith("error:")]
    assert len(errors) == 1 and "the file-size limit was reached (200.0 KiB)" in errors[0] and "drawer-close-v3__0000.hdf5" in errors[0]
    assert "Traceback" not in proc.stderr
    assert list(tmp_path.iterdir()) == []  # no store, no temporary, no job folder


@pytest.mark.slow
def test_a_sigterm_whose_checkpoint_meets_a_full_disk_says_so_and_exits(tmp_path, store_path):
    """A SIGTERM mid-stage checkpoints; when that write fails, the stop says what failed (it claimed a
    checkpoint of step -1 and hung), within the process's own exit."""
    proc = clis.run(
        [str(BIN / "vista-train"), "profile=smoke", f"data.path={store_path}", f"hydra.run.dir={tmp_path / 'run'}", "logger=csv"],
        capture_output=True,
        text=True,
        timeout=300,
        env={**os.environ, "VISTA_KILL_AT": "sft@3", "VISTA_KILL_SIGNAL": "TERM"},
        preexec_fn=limited(50),
    )
    assert proc.returncode == 2, proc.stderr[-2000:]
    errors = [line for line in proc.stderr.splitlines() if line.startswith("error:")]
    assert len(errors) == 1 and "file-size limit" in errors[0] and "checkpoints/last.ckpt" in errors[0], proc.stderr[-2000:]
    assert not (tmp_path / "run").exists()  # nothing to resume from: the job folder goes


def test_an_episode_log_keeps_whole_rows_when_the_disk_fills(tmp_path):
    log = tmp_path / "episodes.jsonl"
    script = (
        "import sys; from vista_exp.fileio import append_jsonl\n"
        "from vista_exp.errors import DiskFull\n"
        "try:\n"
        "    for i in range(10000): append_jsonl(sys.argv[1], {'episode': i, 'pad': 'x' * 100})\n"
        "except DiskFull as err: print(err.problem); sys.exit(2)\n"
    )
    proc = subprocess.run([sys.executable, "-c", script, str(log)], capture_output=True, text=True, timeout=120, preexec_fn=limited(8))
    assert proc.returncode == 2 and "the file-size limit was reached" in proc.stdout, proc.stderr
    rows = read_jsonl(log)
    assert log.read_bytes().endswith(b"\n") and [r["episode"] for r in rows] == list(range(len(rows))) and len(rows) > 10


def test_the_full_disk_message_names_the_file_and_what_is_free(tmp_path):
    full = full_disk_error(OSError(errno.ENOSPC, "No space left on device"), tmp_path / "x.hdf5", written=3 * 1024**2)
    assert isinstance(full, DiskFull)
    assert "no space left on the device while writing" in full.problem and "(3.0 MiB of it were written)" in full.problem
    assert "are free there" in full.problem and "free more than 3.0 MiB" in full.fix
    # HDF5 reports the failed write of a close as a RuntimeError whose text alone carries the errno
    assert full_disk_error(RuntimeError("Can't decrement id ref count (errno = 28, error message = 'No space')")) is not None
    assert full_disk_error(RuntimeError("something else")) is None
    assert full_disk_error(OSError(errno.ENOENT, "missing")) is None


def tmpfs(tmp_path: Path, options: str, without: str):
    """A tmpfs mounted at tmp_path/fs for the test (root with the mount capability; skipped with the reason
    otherwise), unmounted after it."""
    mount = tmp_path / "fs"
    mount.mkdir()
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(mount)], capture_output=True, text=True)
    if done.returncode:
        pytest.skip(f"cannot mount a tmpfs here ({done.stderr.strip()}): {without}")
    yield mount
    subprocess.run(["umount", str(mount)], check=True)


@pytest.fixture
def small_tmpfs(tmp_path):
    """A 256 KiB tmpfs: a real ENOSPC."""
    yield from tmpfs(tmp_path, "size=256k", "the ENOSPC path is covered by the EFBIG tests")


def test_a_real_enospc_while_a_shard_is_written_removes_the_cut_shard(store_path, small_tmpfs):
    from vista_exp.data.store import EpisodeStore, create_store, write_shard

    episodes = [EpisodeStore(store_path).episode(i) for i in range(6)]
    root = create_store(small_tmpfs / "st", action_dim=7, cameras=["image"])
    with pytest.raises(DiskFull, match=r"no space left on the device while writing '.*big\.hdf5'.*are free there"):
        write_shard(root, "big", episodes * 40, compression=None)
    assert sorted(p.name for p in root.iterdir()) == ["meta.json"]


# --- a read-only filesystem ----------------------------------------------------------------------------------


@pytest.fixture
def read_only(tmp_path):
    """A read-only tmpfs: root is refused too (chmod would not stop root, which the suite may run as)."""
    yield from tmpfs(tmp_path, "ro,size=64k", "as a user, chmod -w stands in")


def test_a_read_only_store_folder_is_one_message(read_only):
    from vista_exp.data.store import create_store

    with pytest.raises(VistaError, match=r"'.*/fs/st' cannot be written: its folder '.*/fs' is on a read-only filesystem"):
        create_store(read_only / "st", action_dim=7, cameras=["image"])


@pytest.mark.slow
def test_a_read_only_job_folder_is_one_message_before_hydra_creates_it(read_only, tmp_path):
    proc = clis.run(
        [str(BIN / "vista-eval"), f"policy={tmp_path}", f"hydra.run.dir={read_only / 'run'}"],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=tmp_path,
    )
    assert proc.returncode == 2 and "Traceback" not in proc.stderr, proc.stderr[-2000:]
    assert f"hydra.run.dir={read_only / 'run'}: '{read_only}' cannot be written" in proc.stderr


# --- files of random bytes -----------------------------------------------------------------------------------


def test_an_episode_log_of_random_bytes_is_one_message(tmp_path):
    log = tmp_path / "episodes.jsonl"
    log.write_bytes(np.random.default_rng(0).integers(0, 256, 4000, dtype=np.uint8).tobytes() + b"\n{}\n")
    with pytest.raises(VistaError, match=r"line 1 of '.*episodes.jsonl' is not JSON text") as err:
        read_jsonl(log)
    assert f"mv '{log}'" in err.value.fix
    # a kill mid-append may cut a multi-byte character in the last line: that line alone is dropped
    log.write_bytes(json.dumps({"a": "é"}).encode() + b"\n" + json.dumps({"b": "é"}, ensure_ascii=False).encode()[:-3])
    assert read_jsonl(log) == [{"a": "é"}]
    append_jsonl(tmp_path / "new.jsonl", {"x": 1})
    assert read_jsonl(tmp_path / "new.jsonl") == [{"x": 1}]


# --- paths that name nothing, checked before anything is built ---------------------------------------------


def test_a_model_path_or_policy_that_names_nothing_is_met_in_validation(tmp_path):
    from vista_exp.validate import validate

    with pytest.raises(VistaError, match=r"model.path: '/no/such/folder' names no folder"):
        validate(composed("train", "model=openvla_7b", "model.path=/no/such/folder"), "train")
    partial = tmp_path / "snapshot"
    partial.mkdir()
    (partial / "config.json").write_text("{}")
    (partial / "model.safetensors.index.json").write_text('{"weight_map": {"a": "model-00001-of-00002.safetensors"}}')
    with pytest.raises(VistaError) as err:  # every missing part in one message
        validate(composed("train", "model=openvla_7b", f"model.path={partial}"), "train")
    assert "the shard model-00001-of-00002.safetensors that model.safetensors.index.json lists" in err.value.problem
    assert "a tokenizer (tokenizer.json or tokenizer.model)" in err.value.problem
    with pytest.raises(VistaError, match="policy: '/no/such' names no folder"):
        validate(composed("eval", "eval=libero", "policy=/no/such"), "eval")
    folder = tmp_path / "policy"
    folder.mkdir()
    (folder / "policy.json").write_text("{}")
    with pytest.raises(VistaError, match="lacks normalizer.json, model.safetensors"):
        validate(composed("eval", "eval=metaworld", f"policy={folder}"), "eval")
    with pytest.raises(VistaError, match="lacks .*action statistics"):  # a released snapshot must carry them to act
        validate(composed("eval", "eval=metaworld", f"policy={partial}"), "eval")


# --- a SIGTERM while a stage writes its policy ------------------------------------------------------------------


@pytest.mark.slow
def test_a_sigterm_while_the_policy_is_written_resumes_without_retraining(tmp_path, store_path):
    from safetensors.torch import load_file

    def train(run: Path, **env):
        return clis.run(
            [str(BIN / "vista-train"), "profile=smoke", f"data.path={store_path}", f"hydra.run.dir={run}", "logger=csv"],
            capture_output=True,
            text=True,
            timeout=600,
            env={**os.environ, **env},
        )

    reference = train(tmp_path / "reference")
    assert reference.returncode == 0, reference.stderr[-2000:]
    stopped = train(tmp_path / "run", VISTA_KILL_AT="sft@6:policy", VISTA_KILL_SIGNAL="TERM")
    assert stopped.returncode == 143, stopped.stderr[-2000:]
    assert "stopped by SIGTERM after step 6, while writing the policy; checkpoint" in stopped.stderr
    assert "holds step 6" in stopped.stderr and "Traceback" not in stopped.stderr
    assert not (tmp_path / "run" / "policy").exists() and not list((tmp_path / "run").glob(".policy.*"))
    resumed = train(tmp_path / "run")
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    summary = json.loads((tmp_path / "run" / "train_summary.json").read_text())
    assert summary["resumed_from_step"] == 6 and summary["steps"] == 6 and summary["metrics"]  # nothing retrained
    ours, theirs = (load_file(str(r / "policy" / "model.safetensors")) for r in (tmp_path / "run", tmp_path / "reference"))
    assert ours.keys() == theirs.keys() and all((ours[k] == theirs[k]).all() for k in ours)
    assert not (tmp_path / "run" / "checkpoints").exists()
    shutil.rmtree(tmp_path / "reference")
