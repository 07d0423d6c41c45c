"""Damaged, truncated, empty or foreign files get one message naming the file and the fix, never a traceback
(each case damages a copy of a real file the project or a released layout writes)."""

import json
import shutil
import struct

import h5py
import numpy as np
import pytest
from omegaconf import OmegaConf

from vista_exp.data.store import EpisodeStore
from vista_exp.errors import VistaError
from vista_exp.models import load_policy


@pytest.fixture(scope="module")
def policy(cfg, tmp_path_factory):
    """A smoke-profile Stage 0 policy folder (trained for a few steps)."""
    from vista_exp.train import run

    c = OmegaConf.merge(
        cfg,
        {
            "output_dir": str(tmp_path_factory.mktemp("policy")),
            "trainer": {"max_steps": 2},
            "logger": {"wandb": {"enabled": False}},
            "vc": {"enabled": False},
        },
    )
    run(c)
    return c.output_dir + "/policy"


def copy(src, tmp_path, name):
    dst = tmp_path / name
    shutil.copytree(src, dst)
    return dst


def truncate(path, keep: float = 0.5):
    data = path.read_bytes()
    path.write_bytes(data[: int(len(data) * keep)])


STORE_CASES = {
    "truncated shard": (lambda root: truncate(sorted(root.glob("*.hdf5"))[0]), "is not a readable HDF5 shard"),
    "random-bytes shard": (
        lambda root: (root / "zz.hdf5").write_bytes(np.random.default_rng(0).bytes(4096)),
        "is not a readable HDF5 shard",
    ),
    "foreign HDF5 shard": (
        lambda root: h5py.File(root / "zz.hdf5", "w").create_dataset("x", data=[1]).file.close(),
        "without the store's data/demo_<i> groups",
    ),
    "empty meta.json": (lambda root: (root / "meta.json").write_text(""), "meta.json' is empty"),
    "truncated meta.json": (lambda root: truncate(root / "meta.json"), "meta.json' is not valid JSON"),
    "foreign meta.json": (lambda root: (root / "meta.json").write_text("[1, 2]"), "is not a vista-episodes store"),
}


@pytest.mark.parametrize("case", list(STORE_CASES))
def test_damaged_store_files_are_named(store_path, tmp_path, case):
    root = copy(store_path, tmp_path, "store")
    damage, needle = STORE_CASES[case]
    damage(root)
    with pytest.raises(VistaError) as err:
        EpisodeStore(root)
    assert needle in err.value.problem and err.value.fix


def test_damaged_stats_are_named_and_stale_stats_recomputed(store_path, tmp_path):
    root = copy(store_path, tmp_path, "store")
    (root / "stats.json").write_text('{"q01": [')
    with pytest.raises(VistaError, match="stats.json' is not valid JSON") as err:
        EpisodeStore(root).stats()
    assert "recomputes" in err.value.fix
    stats = json.loads((store_path / "stats.json").read_text()) if (store_path / "stats.json").exists() else None
    (root / "stats.json").unlink()
    fresh = EpisodeStore(root).stats()
    assert fresh.shards == EpisodeStore(root).coverage()
    # a shard added without rewriting stats.json (a writer killed in between): the statistics follow the shards
    first = sorted(root.glob("*.hdf5"))[0]
    shutil.copy(first, root / "zz_extra.hdf5")
    grown = EpisodeStore(root)
    recomputed = grown.stats()
    assert recomputed.num_episodes == len(grown) > fresh.num_episodes
    assert json.loads((root / "stats.json").read_text())["shards"] == grown.coverage()
    (root / "stats.json").write_text(json.dumps({**json.loads((root / "stats.json").read_text()), "q99": [float("nan")] * 7}))
    with pytest.raises(VistaError, match="not 7 finite numbers"):
        EpisodeStore(root).stats()
    del stats


POLICY_CASES = {
    "empty policy.json": (lambda p: (p / "policy.json").write_text(""), "policy.json' is empty"),
    "foreign policy.json": (lambda p: (p / "policy.json").write_text('{"name": "x"}'), "is not a vista-exp policy description"),
    "missing normalizer.json": (lambda p: (p / "normalizer.json").unlink(), "normalizer.json' is missing"),
    "truncated normalizer.json": (lambda p: truncate(p / "normalizer.json"), "normalizer.json' is not valid JSON"),
    "missing model.safetensors": (lambda p: (p / "model.safetensors").unlink(), "weights"),
    "truncated model.safetensors": (lambda p: truncate(p / "model.safetensors"), "is not a readable safetensors file"),
}


@pytest.mark.slow
@pytest.mark.parametrize("case", list(POLICY_CASES))
def test_damaged_policy_files_are_named(policy, tmp_path, case):
    folder = copy(policy, tmp_path, "policy")
    load_policy(folder)  # intact, it loads
    damage, needle = POLICY_CASES[case]
    damage(folder)
    with pytest.raises(VistaError) as err:
        load_policy(folder)
    assert needle in err.value.problem and "train it again" in err.value.fix


def test_damaged_results_json_is_named_by_the_report(tmp_path):
    from vista_exp.report.tables import collect

    (tmp_path / "job").mkdir()
    (tmp_path / "job" / "results.json").write_text('{"success_rate": 0.5, "tasks"')
    with pytest.raises(VistaError, match="results.json' is not valid JSON") as err:
        collect(tmp_path)
    assert "evaluate again" in err.value.fix


def test_tfrecord_framing_is_checked(tmp_path):
    from vista_exp.data.importers.tfrecord import read_records, write_records

    good = tmp_path / "good.tfrecord"
    write_records(good, [b"first record", b"second"])
    assert list(read_records(good)) == [b"first record", b"second"]
    junk = tmp_path / "junk.tfrecord"  # random bytes: today a multi-gigabyte allocation
    junk.write_bytes(np.random.default_rng(1).bytes(1000))
    with pytest.raises(VistaError, match="length checksum|more than the file has left"):
        list(read_records(junk))
    huge = tmp_path / "huge.tfrecord"  # a valid length checksum over an impossible length
    from vista_exp.data.importers.tfrecord import masked_crc

    length = struct.pack("<Q", 1 << 40)
    huge.write_bytes(length + struct.pack("<I", masked_crc(length)) + b"x" * 100)
    with pytest.raises(VistaError, match="more than the file has left"):
        list(read_records(huge))
    flipped = tmp_path / "flipped.tfrecord"
    data = bytearray(good.read_bytes())
    data[14] ^= 0xFF  # a byte inside the first record's data
    flipped.write_bytes(bytes(data))
    with pytest.raises(VistaError, match="record 0 .* bad data checksum"):
        list(read_records(flipped))
    cut = tmp_path / "cut.tfrecord"
    cut.write_bytes(good.read_bytes()[:8])
    with pytest.raises(VistaError, match="ends inside the header of record 0"):
        list(read_records(cut))


def test_libero_importer_refuses_another_layout(store_path, tmp_path):
    from vista_exp.data.importers.libero_hdf5 import read_libero_hdf5

    ours = sorted(store_path.glob("*.hdf5"))[0]  # one of our own store's shards
    with pytest.raises(VistaError, match="no actions \\[T, 7\\]|no obs/agentview_rgb") as err:
        list(read_libero_hdf5(ours))
    assert "LIBERO's released" in err.value.fix
    junk = tmp_path / "x_demo.hdf5"
    junk.write_bytes(b"not hdf5 at all" * 10)
    with pytest.raises(VistaError, match="is not a readable HDF5 file"):
        list(read_libero_hdf5(junk))


def test_lerobot_malformed_parquet_and_info(tmp_path):
    from test_importers import write_lerobot

    from vista_exp.data.importers.lerobot import read_lerobot

    root = tmp_path / "lerobot"
    write_lerobot(root, False)
    (root / "data" / "chunk-000" / "episode_000001.parquet").write_bytes(b"PAR1 not really")
    with pytest.raises(VistaError, match="episode_000001.parquet' is not a readable parquet file"):
        list(read_lerobot(root))
    (root / "meta" / "info.json").write_text("")
    with pytest.raises(VistaError, match="info.json' is empty"):
        list(read_lerobot(root))
