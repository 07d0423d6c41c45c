"""Snapshots of our own (vista-snapshot): a random one in the released layout, Stage 0 trained from it on
Meta-World, the trained policy exported in the same layout and started from again; the prior's task split."""

import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from conftest import MW_TASKS, compose_named, train_pinned

from vista_exp.actions.normalizer import Normalizer
from vista_exp.envs.metaworld_env import INSTRUCTIONS, SUITES
from vista_exp.errors import VistaError
from vista_exp.fileio import read_json
from vista_exp.models import load_policy
from vista_exp.models.hf_tokenizer import HFTokenizer
from vista_exp.models.released import export_snapshot, main, snapshot_texts

ROOT = Path(__file__).resolve().parents[1]
TINY = ("profile=smoke", "model=prismatic_tiny", "data=metaworld_mt50")  # vista-snapshot init's overrides here


def snapshot_cli(capsys, *args: str) -> tuple[int, str]:
    """vista-snapshot's entry point in this process: (exit code, what it printed)."""
    try:
        main(list(args))
        code = 0
    except SystemExit as exit_:
        code = exit_.code
    out = capsys.readouterr()
    return code, out.out + out.err


@pytest.fixture(scope="module")
def from_snapshot(mw_store, tmp_path_factory) -> dict[str, Path]:
    """A random prismatic_tiny snapshot over the MT50 prompts, and a smoke Stage 0 policy trained from it on
    Meta-World (vista-train's entry point, in this process)."""
    root = tmp_path_factory.mktemp("prior")
    main(["init", str(root / "init"), *TINY, "seed=0"])
    train_pinned(
        compose_named(
            "train",
            "profile=smoke",
            "threads=2",
            "data=metaworld_mt50",
            f"data.path={mw_store}",
            f"data.tasks=[{','.join(MW_TASKS)}]",
            "data.render_size=32",
            "model=prismatic_tiny",
            f"model.path={root / 'init'}",
            "logger=csv",
            "trainer.progress_bar=none",
            f"output_dir={root / 'train'}",
        )
    )
    return {"root": root, "init": root / "init", "policy": root / "train" / "policy"}


def test_init_is_seeded_and_its_vocabulary_holds_every_prompt_apart_from_the_action_bins(from_snapshot, tmp_path, capsys):
    init = from_snapshot["init"]
    code, out = snapshot_cli(capsys, "init", str(tmp_path / "again"), *TINY, "seed=0")
    assert code == 0 and "wrote a random prismatic snapshot over 100 prompts of metaworld_mt50" in out
    assert (tmp_path / "again" / "model-00001-of-00001.safetensors").read_bytes() == (
        init / "model-00001-of-00001.safetensors"
    ).read_bytes()
    assert (tmp_path / "again" / "tokenizer.json").read_bytes() == (init / "tokenizer.json").read_bytes()
    # the same command again keeps the folder; another seed is another snapshot, refused over it
    assert snapshot_cli(capsys, "init", str(tmp_path / "again"), *TINY, "seed=0") == (
        0,
        f"{tmp_path / 'again'} is already a random prismatic snapshot over 100 prompts of metaworld_mt50: kept\n",
    )
    code, out = snapshot_cli(capsys, "init", str(tmp_path / "again"), *TINY, "seed=1")
    assert code == 2 and out.count("\n") == 2 and "is not the snapshot this command makes" in out

    tok = HFTokenizer.from_folder(init)
    cfg = compose_named("train", "data=metaworld_mt50", "model=prismatic_tiny")
    texts = snapshot_texts(cfg)
    assert len(texts) == 2 * len(SUITES["metaworld_mt50"])  # the instruction and the track prompt of every task
    bins = set(range(tok.vocab_size - 256, tok.vocab_size))
    for text in texts:
        ids = tok.encode(text)
        assert tok.unk_id not in ids and not bins & set(ids), text
        assert ids[-1] == tok.space_id  # "...Out: " ends in Llama's "▁", as OpenVLA's training text
    config = read_json(init / "config.json")
    assert config["text_config"]["vocab_size"] % 64 == 0 and config["text_config"]["vocab_size"] > tok.image_id
    assert config["pad_token_id"] == tok.pad_id == len(tok) - 1


def test_a_trained_policy_exported_acts_as_the_policy_and_is_a_starting_point(from_snapshot, mw_store, capsys):
    policy, root = from_snapshot["policy"], from_snapshot["root"]
    code, out = snapshot_cli(capsys, "export", str(policy), str(root / "prior"))
    assert code == 0 and f"into {root / 'prior'}" in out
    assert snapshot_cli(capsys, "export", str(policy), str(root / "prior"))[0] == 0  # again: kept

    snapshot = root / "prior"
    statistics = read_json(snapshot / "dataset_statistics.json")
    trained, exported = load_policy(policy), load_policy(snapshot)
    assert list(statistics) == ["metaworld_mt50"]
    assert Normalizer.from_openvla(statistics, "metaworld_mt50").to_dict() == trained.normalizer.to_dict()
    assert (exported.horizon, exported.prompt, exported.head.name) == (8, trained.prompt, "discrete")
    assert exported.data_info["tasks"] == list(MW_TASKS) and exported.data_info["render_size"] == 32
    frames = list(np.random.default_rng(0).integers(0, 256, (3, 32, 32, 3), dtype=np.uint8))
    prompts = [INSTRUCTIONS[MW_TASKS[i % 2]] for i in range(3)]
    np.testing.assert_array_equal(exported.act(frames, prompts), trained.act(frames, prompts))

    # a stage starts from it with model.path=: the snapshot's weights, exactly
    from vista_exp.train import setup

    cfg = compose_named(
        "train",
        "profile=smoke",
        "data=metaworld_mt50",
        f"data.path={mw_store}",
        "data.render_size=32",
        "model=prismatic_tiny",
        f"model.path={snapshot}",
        "output_dir=/tmp/x",
    )
    started = setup(cfg)[0]
    for (name, a), (_, b) in zip(sorted(started.llava.state_dict().items()), sorted(trained.llava.state_dict().items())):
        assert torch.equal(a, b), name


def test_export_refuses_what_the_released_layout_cannot_hold(from_snapshot, mw_policies, tmp_path, capsys):
    code, out = snapshot_cli(capsys, "export", str(mw_policies["discrete"]), str(tmp_path / "a"))
    assert code == 2 and "was trained from scratch" in out and "vista-snapshot init" in out and not (tmp_path / "a").exists()
    code, out = snapshot_cli(capsys, "export", str(from_snapshot["policy"]), str(from_snapshot["init"]))
    assert code == 2 and "is not the snapshot this command makes" in out
    with pytest.raises(VistaError, match="not a policy folder of ours"):
        export_snapshot(from_snapshot["init"], tmp_path / "b")
    code, out = snapshot_cli(capsys, "init", str(tmp_path / "c"), "model=tiny", "data=metaworld_mt50")
    assert code == 2 and "is not OpenVLA's Prismatic architecture" in out and not (tmp_path / "c").exists()
    code, out = snapshot_cli(capsys, "init", str(tmp_path / "c"), "model=prismatic_cpu")
    assert code == 2 and "names no simulator" in out and "data=metaworld_mt50" in out


def test_the_prior_split_is_mt50_without_the_study_tasks_and_the_held_out_ones():
    sys.path.insert(0, str(ROOT / "experiments" / "metaworld_prior"))
    sys.path.insert(0, str(ROOT / "experiments" / "metaworld_study"))
    try:
        import run_pretrain
        import run_study
    finally:
        del sys.path[:2]
    study = run_study.TASKS.strip("[]").split(",")
    assert list(run_pretrain.SPLIT.study) == study
    train, held = set(run_pretrain.TRAIN), set(run_pretrain.HELD_OUT)
    assert len(train) == 43 and not train & held and not train & set(study) and not held & set(study)
    assert train | held | set(study) == set(SUITES["metaworld_mt50"])
    readme = (ROOT / "experiments" / "metaworld_prior" / "README.md").read_text()
    assert all(f"`{task}`" in readme for task in [*held, *study])


def test_the_shipped_prior_is_the_recorded_snapshot_and_a_starting_point(mw_store):
    """experiments/metaworld_prior/prior: the files make pretrain published (their digests as it recorded them),
    a policy as trained (H = 8, its prompt, its 43 tasks' statistics), and any stage's start by model.path=."""
    sys.path.insert(0, str(ROOT / "experiments" / "metaworld_prior"))
    try:
        import run_pretrain
    finally:
        sys.path.pop(0)
    record = read_json(run_pretrain.RECORD)
    assert run_pretrain.snapshot_digests(run_pretrain.SHIPPED) == record["snapshot"]
    assert record["steps"] == run_pretrain.FIRST_STEPS and len(record["weights_sha256"]) == 64
    assert sum(f.stat().st_size for f in run_pretrain.SHIPPED.iterdir()) <= 20e6  # what the repository may carry
    prior = load_policy(run_pretrain.SHIPPED)
    assert (prior.horizon, prior.head.name, prior.data_info["suite"]) == (8, "discrete", "metaworld_mt50")
    assert prior.data_info["tasks"] == run_pretrain.TRAIN and "store" not in prior.data_info
    from vista_exp.train import setup

    overrides = ["profile=smoke", "data=metaworld_mt50", f"data.path={mw_store}", "data.render_size=32", "model=prismatic_cpu"]
    cfg = compose_named("train", *overrides, f"model.path={run_pretrain.SHIPPED}", "model.image_size=64", "output_dir=/tmp/x")
    started = setup(cfg)[0]
    for (name, a), (_, b) in zip(sorted(started.llava.state_dict().items()), sorted(prior.llava.state_dict().items())):
        assert torch.equal(a, b), name
