"""Track annotation on real Meta-World demonstrations: the simulator oracle, LK against it, the track store,
resuming, the track and paired datasets, and the bad-input messages."""

import os

import numpy as np
import pytest
from hydra import compose, initialize_config_dir

os.environ.setdefault("MUJOCO_GL", "egl")

from conftest import CONF  # noqa: E402

from vista_exp.errors import VistaError  # noqa: E402

TASKS = "[drawer-close-v3,window-open-v3]"


def demos_cfg(path, *extra):
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        return compose(
            config_name="demos",
            overrides=[
                f"data.path={path}",
                "data.render_size=128",
                "demos.per_task=1",
                "demos.block=1",
                "demos.workers=2",
                f"data.tasks={TASKS}",
                "demos.oracle=true",
                *extra,
            ],
        )


def annotate_cfg(path, *extra):
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        # the paper's thresholds, scaled from 256 px to these 128-px frames (1 px and 5 px)
        return compose(config_name="annotate", overrides=[f"data.path={path}", "tracks.workers=1", "tracks.previews=2", *extra])


@pytest.fixture(scope="module")
def oracle_store(tmp_path_factory):
    from vista_exp.demos import run

    path = tmp_path_factory.mktemp("mw_oracle") / "store"
    run(demos_cfg(path))
    return path


@pytest.fixture(scope="module")
def episode(oracle_store):
    from vista_exp.data.store import EpisodeStore
    from vista_exp.envs.oracle import KEYS

    store = EpisodeStore(oracle_store)
    return store.frames(0), store.extra(0, KEYS)


def grid_queries(size=128, n_side=30):
    from vista_exp.tracking.segments import grid_points

    g = grid_points(size, size, n_side)
    return np.concatenate([np.zeros((len(g), 1), np.float32), g], 1)


@pytest.mark.slow
def test_oracle_tracks_land_on_the_body_they_started_on(episode):
    from vista_exp.tracking.sim_oracle import SimOracleTracker

    frames, oracle = episode
    seg = {k: v[:32] for k, v in oracle.items()}
    q = grid_queries()
    tracks, visible = SimOracleTracker()(frames[:32], q, seg)
    r, c = np.round(q[:, 2]).astype(int), np.round(q[:, 1]).astype(int)
    body0 = seg["oracle_body"][0][r, c]
    assert visible[:, 0].tolist() == (body0 >= 0).tolist()
    np.testing.assert_allclose(tracks[:, 0], q[:, 1:])
    agree = []
    for t in range(32):
        m = visible[:, t]
        seen = seg["oracle_body"][t][np.round(tracks[m, t, 1]).astype(int), np.round(tracks[m, t, 0]).astype(int)]
        agree.append(np.mean(seen == body0[m]))
    # projection, body poses and the image flip all have to be right for this to hold
    assert np.mean(agree) > 0.97
    moved = np.abs(np.diff(tracks, axis=1)).sum(-1).mean(1)
    assert (moved > 0.3).sum() >= 5 and np.median(moved) < 0.05  # the arm moves, the scene does not


@pytest.mark.slow
def test_lk_against_the_oracle_on_a_real_demonstration(episode):
    from vista_exp.tracking.lk import LKTracker
    from vista_exp.tracking.sim_oracle import SimOracleTracker

    frames, oracle = episode
    errors = []
    for start in (0, 16, 32):
        seg = {k: v[start : start + 32] for k, v in oracle.items()}
        q = grid_queries()
        truth, tv = SimOracleTracker()(frames[start : start + 32], q, seg)
        lk, lv = LKTracker()(frames[start : start + 32], q)
        moving = np.abs(np.diff(truth, axis=1)).sum(-1).mean(1) > 0.3
        both = tv & lv & moving[:, None]
        both[:, 0] = False  # the query frame is exact by construction
        errors.append(np.linalg.norm(lk - truth, axis=-1)[both])
    err = np.concatenate(errors)
    print(
        f"LK vs sim_oracle on moving points, Meta-World drawer-close at 128 px: median {np.median(err):.2f} px over {err.size} point-frames"
    )
    assert err.size > 50 and np.median(err) < 3.0


@pytest.mark.slow
def test_annotate_writes_a_track_store_resumes_and_pairs(oracle_store, capsys):
    from vista_exp.data.store import EpisodeStore
    from vista_exp.tracking.annotate import run
    from vista_exp.tracking.store import TrackStore, episode_file

    summary = run(annotate_cfg(oracle_store))
    root = oracle_store / "tracks" / "lk"
    assert (root / "summary.json").exists() and (root / "histogram.png").exists() and len(summary["previews"]) == 2
    store = EpisodeStore(oracle_store)
    tracks = TrackStore(root, store)
    assert sum(summary["histogram"]) == store.num_frames
    counts = np.concatenate([tracks.count(e) for e in range(len(store))])
    assert counts.max() <= 16 and summary["frames_without_tracks"] == int((counts == 0).sum())
    pts, vis = tracks.tracks(0, int(np.flatnonzero(tracks.count(0))[0]))
    assert pts.shape[1:] == (8, 2) and vis[:, 0].all()  # drawn from where the point is seen at t
    # resume: a finished episode is not redone, a missing one is
    first = episode_file(root, store.key(0))
    stamp = first.stat().st_mtime_ns
    episode_file(root, store.key(1)).unlink()
    capsys.readouterr()
    again = run(annotate_cfg(oracle_store))
    assert "1 episode(s) already annotated, 1 to track" in capsys.readouterr().out
    assert first.stat().st_mtime_ns == stamp and again["histogram"] == summary["histogram"]
    assert not list(root.rglob("*.tmp"))
    # the same store annotated with other settings is refused instead of mixed
    with pytest.raises(VistaError, match="different settings"):
        run(annotate_cfg(oracle_store, "tracks.n_tracks=8"))


@pytest.mark.slow
def test_sim_oracle_annotation_uses_the_recorded_state(oracle_store):
    from vista_exp.tracking.annotate import run

    summary = run(annotate_cfg(oracle_store, "tracker=sim_oracle"))
    assert summary["tracker"] == "sim_oracle" and summary["mean_tracks_per_frame"] > 1


@pytest.mark.slow
def test_track_and_paired_datasets_share_the_sample_code(oracle_store):
    from vista_exp.data.datamodule import PairedDataModule, TrackDataModule, TrackView, open_store
    from vista_exp.tracking.annotate import run
    from vista_exp.tracking.store import TrackStore
    from vista_exp.train import prompts, setup

    run(annotate_cfg(oracle_store))
    from conftest import compose_cfg

    cfg = compose_cfg(
        "profile=smoke",
        f"data.path={oracle_store}",
        "data=metaworld_mt10",
        f"data.path={oracle_store}",
        "data.num_workers=0",
        "data.batch_size=2",
        "model.image_size=64",
    )
    vla, _, _ = setup(cfg)
    store = open_store(cfg.data)
    tracks = TrackStore(oracle_store / "tracks" / "lk", store)
    both = prompts(cfg)
    instruction = both.instruction
    builder = vla.sample_builder(False)
    view = TrackView(tracks, on_empty="skip")
    dm = TrackDataModule(store, builder, both, None, 2, view, val_fraction=0.0)
    dm.setup()
    kept = dm.train_set
    assert len(kept) == store.num_frames - kept.empty_frames
    e, t = kept.index[0]
    sample = kept[0]
    plain = builder(store.frame(e, t), store.attrs(e)["language"], kept.chunk(e, t), instruction)
    assert not np.array_equal(sample["pixel_values"], plain["pixel_values"])  # overlaid
    np.testing.assert_array_equal(sample["actions"], plain["actions"])
    assert len(sample["input_ids"]) > len(plain["input_ids"])  # the track prompt is longer
    paired = PairedDataModule(store, builder, both, None, 2, view, val_fraction=0.0)
    paired.setup()
    pair = paired.train_set[0]
    np.testing.assert_array_equal(pair["plain"]["input_ids"], plain["input_ids"])
    np.testing.assert_array_equal(pair["track"]["input_ids"], sample["input_ids"])
    np.testing.assert_array_equal(pair["plain"]["pixel_values"], plain["pixel_values"])
    np.testing.assert_array_equal(pair["track"]["pixel_values"], sample["pixel_values"])
    batch = next(iter(paired.train_dataloader()))
    assert set(batch) == {"plain", "track"} and batch["plain"]["actions"].shape == (2, 8, 4)
    np.testing.assert_array_equal(batch["plain"]["actions"], batch["track"]["actions"])


def test_bad_tracker_input_is_refused_clearly():
    from vista_exp.tracking.lk import LKTracker

    with pytest.raises(VistaError, match=r"uint8 \[T, H, W, 3\]"):
        LKTracker()(np.zeros((4, 16, 16, 3), np.float32), np.zeros((1, 3)))
    with pytest.raises(VistaError, match=r"uint8 \[T, H, W, 3\]"):
        LKTracker()(np.zeros((4, 16, 16), np.uint8), np.zeros((1, 3)))
    with pytest.raises(VistaError, match=r"\[N, 3\]"):
        LKTracker()(np.zeros((4, 16, 16, 3), np.uint8), np.zeros((1, 2)))


def test_bad_annotation_settings_are_refused(store_path, tmp_path):
    from vista_exp.tracking.annotate import TrackSettings, run

    cfg = annotate_cfg(store_path, "data=synthetic", f"data.path={store_path}", "tracks.n_tracks=901")
    with pytest.raises(VistaError, match="larger than the 30x30 grid's N=900"):
        run(cfg)
    with pytest.raises(VistaError, match="segment_length=32 is longer than episode"):
        TrackSettings.from_cfg(annotate_cfg(store_path).tracks, 8).check_episode("demo/demo_0", 20)
    with pytest.raises(VistaError, match="does not exist"):
        run(annotate_cfg(tmp_path / "nowhere"))


def test_sim_oracle_without_recorded_state_says_how_to_record_it(store_path):
    from vista_exp.tracking.annotate import run

    with pytest.raises(VistaError, match="demos.oracle=true"):
        run(annotate_cfg(store_path, "data=synthetic", f"data.path={store_path}", "tracker=sim_oracle", "tracks.segment_length=null"))


@pytest.mark.parametrize("name,package", [("cotracker", "cotracker"), ("tapnext", "tapnet")])
def test_optional_trackers_say_what_to_install(name, package):
    from omegaconf import OmegaConf

    from vista_exp.tracking.backends import make_tracker

    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        cfg = compose(config_name="annotate", overrides=[f"tracker={name}"])
    with pytest.raises(VistaError, match=f"needs the '{package}' package") as err:
        make_tracker(OmegaConf.create(OmegaConf.to_container(cfg.tracker)))
    assert "pip install" in err.value.fix


@pytest.mark.slow
def test_track_data_that_does_not_pair_with_the_episodes_is_refused(oracle_store, tmp_path):
    import shutil

    from vista_exp.data.store import EpisodeStore
    from vista_exp.tracking.annotate import run
    from vista_exp.tracking.store import TrackStore, episode_file

    run(annotate_cfg(oracle_store))
    tracks = tmp_path / "tracks"
    shutil.copytree(oracle_store / "tracks" / "lk", tracks)
    store = EpisodeStore(oracle_store)
    episode_file(tracks, store.key(1)).unlink()
    with pytest.raises(VistaError, match="does not pair with the instruction data") as err:
        TrackStore(tracks, store)
    assert "vista-annotate" in err.value.fix
