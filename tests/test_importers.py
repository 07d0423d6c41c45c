"""Each importer round-trips a small fixture written here in that dataset's exact on-disk format."""

import json

import cv2
import h5py
import numpy as np
import pytest

from vista_exp.data.importers.cli import run as import_run
from vista_exp.data.importers.tfrecord import encode_example, write_records
from vista_exp.data.store import EpisodeStore
from vista_exp.errors import VistaError


def frames(rng, T, size=16):
    img = rng.integers(0, 255, (T, size, size, 3), dtype=np.uint8)
    img[:, 0, 0] = 255  # a marker in the top-left corner shows the orientation
    return img


def actions_with_noop(rng, T):
    a = rng.uniform(-1, 1, (T, 7)).astype(np.float32)
    a[:, -1] = np.sign(a[:, -1])
    a[2, :6] = 0.0  # a no-op: no motion and the gripper as in the step before
    a[2, 6] = a[1, 6]
    return a


def test_libero_hdf5_round_trip(tmp_path):
    rng = np.random.default_rng(0)
    src = tmp_path / "libero_spatial"
    src.mkdir()
    upright = [frames(rng, 6), frames(rng, 5)]
    acts = [actions_with_noop(rng, 6), actions_with_noop(rng, 5)]
    with h5py.File(src / "pick_up_the_bowl_demo.hdf5", "w") as f:
        data = f.create_group("data")
        data.attrs["problem_info"] = json.dumps({"language_instruction": "pick up the bowl", "problem_name": "x"})
        data.attrs["env_args"] = json.dumps({"env_name": "Libero_Tabletop_Manipulation"})
        for i, (img, a) in enumerate(zip(upright, acts)):
            g = data.create_group(f"demo_{i}")
            g.create_dataset("actions", data=a)
            obs = g.create_group("obs")
            obs.create_dataset("agentview_rgb", data=img[:, ::-1, ::-1])  # LIBERO stores raw, upside-down frames
            obs.create_dataset("eye_in_hand_rgb", data=img[:, ::-1, ::-1])
            for s, d in (("ee_states", 6), ("gripper_states", 2), ("joint_states", 7)):
                obs.create_dataset(s, data=rng.normal(size=(len(a), d)))
    out = import_run("libero-hdf5", str(src), str(tmp_path / "store"))
    store = EpisodeStore(out)
    assert len(store) == 2 and store.attrs(0)["language"] == "pick up the bowl"
    keep = np.array([True, True, False, True, True, True])
    np.testing.assert_array_equal(store.actions(0), acts[0][keep])
    np.testing.assert_array_equal(store.frames(0), upright[0][keep])
    assert store.frame(1, 0)[0, 0].tolist() == [255, 255, 255]
    assert (out / "stats.json").exists()


def test_rlds_round_trip_and_openvla_gripper(tmp_path):
    rng = np.random.default_rng(1)
    src = tmp_path / "libero_spatial_no_noops" / "1.0.0"
    src.mkdir(parents=True)
    episodes = []
    for T in (4, 7):
        img, a = frames(rng, T), actions_with_noop(rng, T)
        a[2, :6] = 0.3  # OpenVLA's RLDS already has no no-ops
        png = [cv2.imencode(".png", x[:, :, ::-1])[1].tobytes() for x in img]
        episodes.append((img, a))
        ex = {
            "steps/observation/image": png,
            "steps/observation/wrist_image": png,
            "steps/observation/state": rng.normal(size=T * 8).astype(np.float32),
            "steps/action": a.reshape(-1),
            "steps/language_instruction": [b"put the bowl on the plate"] * T,
            "steps/is_first": np.eye(1, T, 0, dtype=np.int64)[0],
            "steps/reward": np.zeros(T, np.float32),
            "episode_metadata/file_path": [b"/data/libero_spatial/put_the_bowl_on_the_plate_demo.hdf5"],
        }
        records = encode_example(ex)
        write_records(src / f"libero_spatial-train.tfrecord-0000{T % 2}-of-00002", [records])
    out = import_run("rlds", str(tmp_path / "libero_spatial_no_noops"), str(tmp_path / "store"), gripper="openvla", wrist=True)
    store = EpisodeStore(out)
    assert len(store) == 2 and store.cameras == ["image", "wrist"] and store.meta["gripper"] == "openvla"
    by_len = {store.lengths[i]: i for i in range(2)}
    img, a = episodes[1]
    e = by_len[7]
    np.testing.assert_array_equal(store.frames(e), img)
    np.testing.assert_allclose(store.actions(e)[:, :6], a[:, :6])
    np.testing.assert_allclose(store.actions(e)[:, 6], 1 - np.clip(a[:, 6], 0, 1))  # 1 = open
    assert store.attrs(e)["task"] == "put_the_bowl_on_the_plate"


def write_lerobot(root, as_video: bool, data_path: str = "data/chunk-{episode_chunk:03d}/episode_{episode_index:06d}.parquet"):
    """A two-episode LeRobot v2.1 dataset in the released layout; returns [(frames, actions)] per episode."""
    pa = pytest.importorskip("pyarrow")
    import pyarrow.parquet as pq

    rng = np.random.default_rng(2)
    (root / "meta").mkdir(parents=True)
    key = "observation.images.image"
    info = {
        "codebase_version": "v2.1",
        "fps": 10,
        "chunks_size": 1000,
        "total_episodes": 2,
        "data_path": data_path,
        "video_path": "videos/chunk-{episode_chunk:03d}/{video_key}/episode_{episode_index:06d}.mp4",
        "features": {
            key: {"dtype": "video" if as_video else "image", "shape": [32, 32, 3]},
            "action": {"dtype": "float32", "shape": [7]},
            "observation.state": {"dtype": "float32", "shape": [8]},
        },
    }
    (root / "meta" / "info.json").write_text(json.dumps(info))
    (root / "meta" / "tasks.jsonl").write_text('{"task_index": 0, "task": "open the drawer"}\n')
    eps = []
    for idx, T in enumerate((5, 8)):
        img = np.repeat(np.repeat(rng.integers(0, 255, (T, 4, 4, 3), dtype=np.uint8), 8, 1), 8, 2)
        a = rng.uniform(-1, 1, (T, 7)).astype(np.float32)
        eps.append((img, a))
        cols = {
            "action": a.tolist(),
            "observation.state": rng.normal(size=(T, 8)).tolist(),
            "episode_index": [idx] * T,
            "frame_index": list(range(T)),
            "task_index": [0] * T,
            "timestamp": [t / 10 for t in range(T)],
        }
        if as_video:
            vdir = root / "videos" / "chunk-000" / key
            vdir.mkdir(parents=True, exist_ok=True)
            w = cv2.VideoWriter(str(vdir / f"episode_{idx:06d}.mp4"), cv2.VideoWriter_fourcc(*"mp4v"), 10, (32, 32))
            for x in img:
                w.write(x[:, :, ::-1])
            w.release()
        else:
            cols[key] = [{"bytes": cv2.imencode(".png", x[:, :, ::-1])[1].tobytes(), "path": None} for x in img]
        (root / "data" / "chunk-000").mkdir(parents=True, exist_ok=True)
        pq.write_table(pa.table(cols), root / "data" / "chunk-000" / f"episode_{idx:06d}.parquet")
    (root / "meta" / "episodes.jsonl").write_text(
        "".join(json.dumps({"episode_index": i, "tasks": ["open the drawer"], "length": len(e[1])}) + "\n" for i, e in enumerate(eps))
    )
    return eps


@pytest.mark.parametrize("as_video", [False, True])
def test_lerobot_round_trip(tmp_path, as_video):
    root = tmp_path / "lerobot"
    eps = write_lerobot(root, as_video)
    out = import_run("lerobot", str(root), str(tmp_path / "store"), drop_noops=False)
    store = EpisodeStore(out)
    assert len(store) == 2 and store.lengths == [5, 8] and store.attrs(1)["language"] == "open the drawer"
    np.testing.assert_array_equal(store.actions(1), eps[1][1])
    if as_video:  # lossy codec: close, not equal
        assert np.abs(store.frames(1).astype(int) - eps[1][0]).mean() < 12
    else:
        np.testing.assert_array_equal(store.frames(1), eps[1][0])


def test_lerobot_data_path_outside_the_dataset_is_refused(tmp_path):
    (tmp_path / "outside").mkdir()
    root = tmp_path / "lerobot"
    write_lerobot(root, False, data_path="../outside/episode_{episode_index:06d}.parquet")
    with pytest.raises(VistaError, match="points outside the dataset"):
        import_run("lerobot", str(root), str(tmp_path / "store"), drop_noops=False)
    assert not (tmp_path / "store").exists()


def test_import_refuses_to_touch_an_existing_store(tmp_path):
    (tmp_path / "store").mkdir()
    with pytest.raises(VistaError, match="already exists"):
        import_run("rlds", str(tmp_path), str(tmp_path / "store"))


def test_failed_import_leaves_nothing(tmp_path):
    src = tmp_path / "bad"
    src.mkdir()
    (src / "x.tfrecord-00000-of-00001").write_bytes(b"\x10\x00\x00")
    with pytest.raises(VistaError, match="truncated"):
        import_run("rlds", str(src), str(tmp_path / "store"))
    with pytest.raises(VistaError, match="truncated"):  # nor the folders it would have created above the store
        import_run("rlds", str(src), str(tmp_path / "new" / "deeper" / "store"))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad"]


def write_libero_demo_file(path, env, demos):
    """LIBERO's original layout: per demo its actions, flattened MuJoCo states and raw (upside-down) frames."""
    with h5py.File(path, "w") as f:
        data = f.create_group("data")
        data.attrs["problem_info"] = json.dumps({"language_instruction": env.instruction})
        for i, (states, frames_, actions) in enumerate(demos):
            g = data.create_group(f"demo_{i}")
            g.create_dataset("actions", data=actions)
            g.create_dataset("states", data=states)
            g.create_group("obs").create_dataset("agentview_rgb", data=frames_[:, ::-1, ::-1])


@pytest.mark.slow
def test_libero_replay_keeps_a_successful_demo_and_drops_a_perturbed_one(tmp_path):
    import os

    os.environ.setdefault("MUJOCO_GL", "egl")
    from vista_exp.data.importers.libero_hdf5 import Replay
    from vista_exp.envs import LIBERO, make_env

    with make_env(LIBERO, "libero_spatial", 0, image_size=32, seed=0) as env:  # record a demonstration the way LIBERO stores it
        obs = env.reset(seed=0)
        states, images, actions = [env.sim_state()], [], []
        for _ in range(10):  # the settling steps the replay takes too
            obs, _, _, _ = env.step(np.array([0, 0, 0, 0, 0, 0, -1.0]))
        expert = env.expert()
        expert.reset()
        success = False
        while not success and len(actions) < env.max_steps:
            a = np.asarray(expert(obs), np.float32)
            images.append(obs["image"])
            actions.append(a)
            obs, success, _, _ = env.step(a)
            states.append(env.sim_state())
        assert success, "the scripted expert failed: no demonstration to replay"
        task = env.task
    actions = np.stack(actions)
    with_noop = np.insert(actions, 5, np.r_[np.zeros(6), actions[4, 6]], axis=0)  # a no-op the replay must skip
    perturbed = actions.copy()
    perturbed[:, :3] *= -1.0  # every move reversed: the bowl is never reached
    src = tmp_path / "libero_spatial"
    src.mkdir()
    frames_ = np.stack(images)
    write_libero_demo_file(
        src / f"{task}_demo.hdf5",
        env,
        [(np.stack(states), np.insert(frames_, 5, frames_[4], axis=0), with_noop), (np.stack(states), frames_, perturbed)],
    )
    out = import_run("libero-hdf5", str(src), str(tmp_path / "replayed"), replay=Replay(image_size=32))
    store = EpisodeStore(out)
    assert len(store) == 1 and store.meta["verified"] and not store.meta["fast_render"] and store.meta["image_size"] == 32
    from vista_exp.envs.rollout import noop_mask

    noops = int(noop_mask(with_noop).sum() + noop_mask(perturbed).sum())  # the expert pauses too (grasping)
    assert store.meta["replay"]["tasks"][task] == {"kept": 1, "dropped": 1, "noops_dropped": noops}
    np.testing.assert_array_equal(store.actions(0), with_noop[~noop_mask(with_noop)])
    assert store.frames(0).shape == (len(store.actions(0)), 32, 32, 3)
    plain = EpisodeStore(import_run("libero-hdf5", str(src), str(tmp_path / "as_is")))
    assert len(plain) == 2 and plain.meta["verified"] is False
