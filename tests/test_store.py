import json

import h5py
import numpy as np
import pytest

from vista_exp.data.store import (
    Episode,
    EpisodeStore,
    create_store,
    finalize_store,
    write_shard,
)
from vista_exp.errors import VistaError


def make_episode(rng, T=5, D=7, size=8, task="t"):
    return Episode(
        images={"agentview": rng.integers(0, 255, (T, size, size, 3), dtype=np.uint8)},
        actions=rng.normal(size=(T, D)).astype(np.float32),
        language=f"do {task}",
        task=task,
        success=True,
        source="scripted",
        seed=7,
    )


def test_round_trip_random_access_and_stats(tmp_path):
    rng = np.random.default_rng(0)
    root = create_store(tmp_path / "s", action_dim=7, cameras=["agentview"])
    eps = [make_episode(rng, T=4 + i, task=f"t{i}") for i in range(3)]
    write_shard(root, "a", eps[:2])
    write_shard(root, "b", eps[2:])
    stats = finalize_store(root)
    store = EpisodeStore(root)
    assert len(store) == 3 and store.lengths == [4, 5, 6] and store.num_frames == 15
    np.testing.assert_array_equal(store.frame(1, 3), eps[1].images["agentview"][3])
    np.testing.assert_array_equal(store.actions(2), eps[2].actions)
    assert store.attrs(1) == {"language": "do t1", "task": "t1", "success": True, "source": "scripted", "seed": 7, "num_samples": 5}
    saved = json.loads((root / "stats.json").read_text())
    assert set(saved) >= {"q01", "q99", "min", "max", "mean", "std"}
    all_a = np.concatenate([e.actions for e in eps]).astype(np.float64)
    np.testing.assert_allclose(saved["q99"], np.quantile(all_a, 0.99, axis=0))
    assert stats.num_episodes == 3
    # robomimic/LIBERO layout
    with h5py.File(root / "a.hdf5") as f:
        assert f["data/demo_1/obs/agentview"].shape == (5, 8, 8, 3)
        assert f["data/demo_1/actions"].dtype == np.float32


def test_failed_write_leaves_nothing_and_keeps_existing_shard(tmp_path):
    rng = np.random.default_rng(1)
    root = create_store(tmp_path / "s", action_dim=7, cameras=["agentview"])
    write_shard(root, "a", [make_episode(rng)])
    before = (root / "a.hdf5").read_bytes()
    bad = make_episode(rng)
    bad.actions[2, 3] = np.nan
    with pytest.raises(VistaError, match="NaN or inf"):
        write_shard(root, "a", [make_episode(rng), bad])
    assert (root / "a.hdf5").read_bytes() == before
    assert sorted(p.name for p in root.iterdir()) == ["a.hdf5", "meta.json"]


def test_wrong_action_dimension_names_the_declaration(tmp_path):
    root = create_store(tmp_path / "s", action_dim=4, cameras=["agentview"])
    with pytest.raises(VistaError, match="action_dim=4"):
        write_shard(root, "a", [make_episode(np.random.default_rng(0), D=7)])
    assert not (root / "a.hdf5").exists()


def test_store_refuses_to_change_its_declaration(tmp_path):
    create_store(tmp_path / "s", action_dim=7, cameras=["agentview"])
    with pytest.raises(VistaError, match="declares action_dim=7"):
        create_store(tmp_path / "s", action_dim=4, cameras=["agentview"])


def test_missing_store_is_a_clear_error(tmp_path):
    with pytest.raises(VistaError, match="no episode store"):
        EpisodeStore(tmp_path / "nowhere")
