"""LeRobot v3.0 in and out: a dataset written by LeRobot's own writer imports (tests/fixtures/lerobot_v30, made
by tests/fixtures/make_lerobot_v30.py), and `vista-export lerobot` writes what our reader and LeRobot read."""

import json
import os
import subprocess
from pathlib import Path

import clis
import numpy as np
import pytest

from vista_exp.data.importers.cli import run as import_run
from vista_exp.data.store import EpisodeStore
from vista_exp.errors import VistaError

FIXTURE = Path(__file__).parent / "fixtures" / "lerobot_v30"
pytest.importorskip("pyarrow")


def test_a_v30_dataset_written_by_lerobot_imports_exactly_and_its_video_within_the_codecs_loss(tmp_path):
    writer = json.loads((FIXTURE / "writer.json").read_text())
    assert writer["codebase_version"] == "v3.0"
    expected = np.load(FIXTURE / "expected.npz")
    wrist = EpisodeStore(
        import_run("lerobot", str(FIXTURE), str(tmp_path / "wrist"), drop_noops=False, image_key="observation.images.wrist")
    )
    video = EpisodeStore(import_run("lerobot", str(FIXTURE), str(tmp_path / "video"), drop_noops=False))  # the first camera: the video
    for store in (wrist, video):
        assert store.lengths == [6, 9]
        for e in range(2):
            np.testing.assert_array_equal(store.actions(e), expected[f"action_{e}"])
            np.testing.assert_array_equal(store.extra(e)["state"], expected[f"state_{e}"])
            assert store.attrs(e)["language"] == str(expected["tasks"][e])
    for e in range(2):
        np.testing.assert_array_equal(wrist.frames(e), expected[f"wrist_{e}"])  # PNG in the parquet rows: lossless
        # the video: frame for frame (a shifted frame would differ by far more than the codec's loss)
        error = np.abs(video.frames(e).astype(int) - expected[f"image_{e}"]).mean(axis=(1, 2, 3))
        assert error.max() < 12, (e, error)


def test_an_unknown_codebase_version_is_one_message(tmp_path):
    import shutil

    root = tmp_path / "v4"
    shutil.copytree(FIXTURE, root)
    info = json.loads((root / "meta" / "info.json").read_text())
    (root / "meta" / "info.json").write_text(json.dumps({**info, "codebase_version": "v4.0"}))
    with pytest.raises(VistaError, match="codebase_version 'v4.0'") as err:
        import_run("lerobot", str(root), str(tmp_path / "store"), drop_noops=False)
    assert "v3.0" in err.value.fix
    (root / "meta" / "tasks.parquet").unlink()
    (root / "meta" / "info.json").write_text(json.dumps(info))
    with pytest.raises(VistaError, match="tasks.parquet"):
        import_run("lerobot", str(root), str(tmp_path / "store"), drop_noops=False)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["v4"]


def exported(tmp_path) -> tuple[Path, Path]:
    """The fixture imported (its video camera and its state), then exported by vista-export."""
    store = import_run("lerobot", str(FIXTURE), str(tmp_path / "store"), drop_noops=False)
    out = tmp_path / "export"
    done = clis.run(["vista-export", "lerobot", str(store), str(out), "--fps", "10"], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    return store, out


def test_an_export_reimports_to_the_same_store(tmp_path):
    store, out = exported(tmp_path)
    info = json.loads((out / "meta" / "info.json").read_text())
    assert info["codebase_version"] == "v3.0" and info["fps"] == 10 and info["total_frames"] == 15
    back = EpisodeStore(import_run("lerobot", str(out), str(tmp_path / "back"), drop_noops=False))
    a = EpisodeStore(store)
    assert back.lengths == a.lengths
    for e in range(len(a)):
        np.testing.assert_array_equal(back.actions(e), a.actions(e))
        np.testing.assert_array_equal(back.frames(e), a.frames(e))
        np.testing.assert_array_equal(back.extra(e)["state"], a.extra(e)["state"])
        assert back.attrs(e)["language"] == a.attrs(e)["language"]
    again = clis.run(["vista-export", "lerobot", str(store), str(out), "--fps", "10"], capture_output=True, text=True)
    assert again.returncode == 2 and "already exists" in again.stderr  # an export never touches an existing folder


LEROBOT_PYTHON = os.environ.get("VISTA_LEROBOT_PYTHON")  # a python with lerobot installed (see make_lerobot_v30.py)


@pytest.mark.skipif(
    not LEROBOT_PYTHON, reason="LeRobot does not install beside this project (lerobot 0.4 pins torch<2.8): set VISTA_LEROBOT_PYTHON"
)
def test_lerobot_opens_an_export_with_its_frames_actions_states_tasks_and_fps(tmp_path):
    store_path, out = exported(tmp_path)
    script = Path(__file__).parent / "fixtures" / "make_lerobot_v30.py"
    offline = {**os.environ, "HF_HUB_OFFLINE": "1"}  # a local folder: LeRobot must not look for it on the hub
    done = subprocess.run([LEROBOT_PYTHON, str(script), str(out), "--check"], capture_output=True, text=True, timeout=600, env=offline)
    assert done.returncode == 0, done.stderr[-3000:]
    seen = json.loads(done.stdout.strip().splitlines()[-1])
    store = EpisodeStore(store_path)
    assert seen["codebase_version"] == "v3.0" and seen["fps"] == 10 and seen["episodes"] == 2 and seen["frames"] == 15
    np.testing.assert_array_equal(np.float32(seen["action"]), np.concatenate([store.actions(e) for e in range(2)]))
    np.testing.assert_array_equal(np.float32(seen["state"]), np.concatenate([store.extra(e)["state"] for e in range(2)]))
    assert seen["task"] == [store.attrs(e)["language"] for e in range(2) for _ in range(store.lengths[e])]
    np.testing.assert_array_equal(np.array(seen["image"]), np.concatenate([store.frames(e) for e in range(2)]))
