"""vista-import calvin: CALVIN's released split layout into the store (windows, actions, language, size, resume)."""

import os

import clis
import numpy as np
import pytest

from vista_exp.data.importers.calvin import import_calvin
from vista_exp.data.store import EpisodeStore
from vista_exp.errors import VistaError

# (first frame, last frame, instruction, task): the annotated windows of the fixture; the last is longer than 64
WINDOWS = [
    (0, 9, "open the drawer", "open_drawer"),
    (5, 14, "push the red block to the left", "push_red_block_left"),
    (20, 27, "turn on the led light", "turn_on_led"),
    (30, 99, "stack the blocks", "stack_block"),
]


def frame_arrays(i: int) -> dict:
    """The arrays of CALVIN's frame i, values derived from i so the test can check every one."""
    rng = np.random.default_rng(i)
    return {
        "rgb_static": rng.integers(0, 255, (200, 200, 3), dtype=np.uint8),
        "rgb_gripper": rng.integers(0, 255, (84, 84, 3), dtype=np.uint8),
        "rgb_tactile": np.zeros((160, 120, 6), np.uint8),
        "depth_static": np.ones((200, 200), np.float32),
        "depth_gripper": np.ones((84, 84), np.float32),
        "depth_tactile": np.zeros((160, 120, 2), np.float32),
        "actions": rng.normal(size=7),
        "rel_actions": np.r_[np.clip(rng.normal(size=6), -1, 1), (-1.0) ** i],
        "robot_obs": rng.normal(size=15),
        "scene_obs": rng.normal(size=24),
    }


def write_calvin(root, split="training", frames=100):
    """A split in CALVIN's released layout: episode_XXXXXXX.npz frames, ep_start_end_ids.npy, lang_annotations/."""
    folder = root / split
    (folder / "lang_annotations").mkdir(parents=True)
    for i in range(frames):
        np.savez_compressed(folder / f"episode_{i:07d}.npz", **frame_arrays(i))
    np.save(folder / "ep_start_end_ids.npy", np.array([[0, 49], [50, frames - 1]]))
    ann = {
        "info": {"episodes": [], "indx": [(s, e) for s, e, _, _ in WINDOWS]},
        "language": {"ann": [w[2] for w in WINDOWS], "task": [w[3] for w in WINDOWS], "emb": np.zeros((len(WINDOWS), 1, 384), np.float32)},
    }
    np.save(folder / "lang_annotations" / "auto_lang_ann.npy", ann, allow_pickle=True)
    return root


def test_windows_become_episodes_with_relative_actions_language_and_size(tmp_path):
    src = write_calvin(tmp_path / "task_ABC_D")
    out = import_calvin(src, tmp_path / "store", split="training", max_frames=64, shard_size=3, progress=False)
    store = EpisodeStore(out)
    assert len(store) == 4 and store.meta["image_size"] == 200 and store.meta["action_dim"] == 7
    assert store.meta["gripper_values"] == {"open": 1.0, "close": -1.0}
    assert [store.attrs(e)["task"] for e in range(4)] == [w[3] for w in WINDOWS]
    assert [store.attrs(e)["language"] for e in range(4)] == [w[2] for w in WINDOWS]
    assert store.lengths == [10, 10, 8, 64]  # the 70-frame window is cut to its first 64
    for e, (start, _, _, _) in enumerate(WINDOWS):
        t = 3
        ref = frame_arrays(start + t)
        np.testing.assert_array_equal(store.frame(e, t), ref["rgb_static"])
        np.testing.assert_allclose(store.actions(e)[t], ref["rel_actions"].astype(np.float32))
        np.testing.assert_allclose(store.extra(e)["scene_obs"][t], ref["scene_obs"].astype(np.float32))
    assert not (tmp_path / ".store.partial").exists()


def test_a_cut_off_import_resumes_keeping_its_finished_shards(tmp_path):
    src = write_calvin(tmp_path / "calvin")
    frame = src / "training" / "episode_0000025.npz"
    saved = frame.read_bytes()
    frame.unlink()  # the third window needs it: the second shard fails, as if the import were killed there
    with pytest.raises(VistaError, match="episode_0000025.npz"):
        import_calvin(src, tmp_path / "store", shard_size=2, progress=False)
    partial = tmp_path / ".store.partial"
    first = partial / "calvin_00000.hdf5"
    assert first.exists() and not (partial / "calvin_00001.hdf5").exists() and not (tmp_path / "store").exists()
    stamp = os.stat(first).st_mtime_ns
    frame.write_bytes(saved)
    out = import_calvin(src, tmp_path / "store", shard_size=2, progress=False)
    assert len(EpisodeStore(out)) == 4
    assert os.stat(out / "calvin_00000.hdf5").st_mtime_ns == stamp  # kept, not written again
    fresh = import_calvin(src, tmp_path / "again", shard_size=2, progress=False)
    assert EpisodeStore(out).fingerprint() == EpisodeStore(fresh).fingerprint()


def test_wrong_inputs_get_one_message(tmp_path):
    with pytest.raises(VistaError, match="no CALVIN training split"):
        import_calvin(tmp_path, tmp_path / "store", progress=False)
    src = write_calvin(tmp_path / "calvin", split="validation")
    with pytest.raises(VistaError, match="unknown CALVIN split"):
        import_calvin(src, tmp_path / "store", split="test", progress=False)
    out = import_calvin(src, tmp_path / "store", split="validation", progress=False)
    with pytest.raises(VistaError, match="already exists"):
        import_calvin(src, out, split="validation", progress=False)
    (src / "validation" / "lang_annotations" / "auto_lang_ann.npy").write_bytes(b"garbage")
    with pytest.raises(VistaError, match="not CALVIN's language annotation file"):
        import_calvin(src, tmp_path / "other", split="validation", progress=False)


def test_the_command_line(tmp_path, capsys):
    from vista_exp.data.importers.cli import main

    src = write_calvin(tmp_path / "calvin", split="validation")
    main(["calvin", str(src), str(tmp_path / "store"), "--split", "validation", "--max-frames", "8"])
    assert "imported 4 episodes (32 frames)" in capsys.readouterr().out


@pytest.mark.slow
def test_data_calvin_abc_tracks_whole_windows_and_trains_in_epochs(tmp_path):
    """The imported store through vista-annotate (whole windows) and a stage given in epochs (profile=paper's
    CALVIN Stages 1-2): steps = ceil(epochs x samples / global batch)."""
    import json
    import sys
    from pathlib import Path

    bin_dir = Path(sys.executable).parent
    store = import_calvin(write_calvin(tmp_path / "calvin"), tmp_path / "store", progress=False)
    annotate = clis.run(
        [str(bin_dir / "vista-annotate"), "data=calvin_abc", f"data.path={store}", f"hydra.run.dir={tmp_path / 'annotate'}"],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert annotate.returncode == 0, annotate.stderr[-2000:]
    meta = json.loads((store / "tracks" / "lk" / "meta.json").read_text())
    assert meta["settings"]["segment_length"] is None  # each window tracked whole
    train = clis.run(
        [
            str(bin_dir / "vista-train"),
            "profile=smoke",
            "data=calvin_abc",
            f"data.path={store}",
            "stage.epochs=0.1",
            "logger=csv",
            "trainer.progress_bar=none",
            "vc.enabled=false",
            f"hydra.run.dir={tmp_path / 'train'}",
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert train.returncode == 0, train.stderr[-2000:]
    summary = json.loads((tmp_path / "train" / "train_summary.json").read_text())
    assert summary["steps"] == 3  # ceil(0.1 x 92 frames / batch 4)


class CreatesAFile:
    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return os.system, (f"touch {self.marker}",)


def test_the_annotation_file_is_read_without_running_pickled_code(tmp_path):
    from vista_exp.data.importers.calvin import read_windows

    src = write_calvin(tmp_path / "task_ABC_D", frames=70)
    folder = src / "training"
    path = folder / "lang_annotations" / "auto_lang_ann.npy"
    # numpy scalars and arrays inside the dict are what numpy's pickles are made of: they load
    ann = np.load(path, allow_pickle=True).item()
    ann["info"]["indx"] = [(np.int64(s), np.int64(e)) for s, e in ann["info"]["indx"]]
    np.save(path, ann, allow_pickle=True)
    assert [w[:2] for w in read_windows(folder)] == [w[:2] for w in WINDOWS]
    marker = tmp_path / "pwned"
    ann["language"]["ann"][0] = CreatesAFile(marker)
    np.save(path, ann, allow_pickle=True)
    with pytest.raises(VistaError, match="posix.system, which is not part of a numpy array") as err:
        read_windows(folder)
    assert str(path) in err.value.problem and not marker.exists()
