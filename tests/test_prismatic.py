"""OpenVLA's Prismatic: the 7B key layout, a tiny snapshot in the released layout written and loaded through the
real loader, the tokenizer, actions and statistics of a snapshot, LoRA where OpenVLA puts it, and bad input."""

import json
from dataclasses import asdict
from pathlib import Path

import clis
import numpy as np
import pytest
import torch
from conftest import compose_cfg
from omegaconf import OmegaConf
from safetensors.torch import load_file, save_file

from vista_exp.errors import VistaError
from vista_exp.models.checkpoint import ARCH, build_from_config, load_released, released_state, save_released
from vista_exp.models.prismatic import build_llava
from vista_exp.models.vit import ViTSpec

FIXTURES = Path(__file__).parent / "fixtures"
OPENVLA_7B = {
    "model_type": "openvla",
    "use_fused_vision_backbone": True,
    "arch_specifier": ARCH,
    "image_sizes": [224, 224],
    "timm_model_ids": ["vit_large_patch14_reg4_dinov2.lvd142m", "vit_so400m_patch14_siglip_224"],
    "text_config": {"model_type": "llama", "vocab_size": 32064, "pad_token_id": 32000},
}
FEATURIZER = ViTSpec(32, 3, 2, 128, patch=8, image_size=32, class_token=True, reg_tokens=4, layer_scale=True, no_embed_class=True)
FUSED = ViTSpec(48, 3, 2, 96, patch=8, image_size=32, attn_pool=True)
STATS = {
    "libero_spatial_no_noops": {
        "action": {
            "mean": [0.0] * 7,
            "std": [1.0] * 7,
            "max": [1.0] * 7,
            "min": [-1.0] * 7,
            "q01": [-0.5, -0.6, -0.7, -0.1, -0.2, -0.3, 0.0],
            "q99": [0.5, 0.6, 0.7, 0.1, 0.2, 0.3, 1.0],
            "mask": [True] * 6 + [False],
        },
        "num_transitions": 100,
        "num_trajectories": 4,
    }
}


def test_the_released_7b_key_list_is_consumed_exactly():
    """Every one of the 982 released tensors (name, shape, dtype) has its parameter, built on the meta device."""
    want = {}
    for line in (FIXTURES / "openvla7b_checkpoint_keys.txt").read_text().splitlines():
        name, rest = line.split(" ", 1)
        shape, dtype = rest.rsplit(" ", 1)
        want[name] = (json.loads(shape), dtype)
    model = build_from_config(OPENVLA_7B, Path("."), 32001).to(torch.bfloat16)
    have = {k: (list(v.shape), str(v.dtype)) for k, v in released_state(model).items()}
    assert len(want) == 982 and sorted(set(have) - set(want)) == [] and sorted(set(want) - set(have)) == []
    assert {k for k in want if have[k] != want[k]} == set()
    assert sum(v.numel() for v in released_state(model).values()) == 7_541_237_184


def llama_style_tokenizer(texts):
    """A small BPE tokenizer with Llama's conventions: metaspace pieces ("▁"), <unk> <s> </s> first, <PAD> added."""
    from tokenizers import Tokenizer, decoders, models, pre_tokenizers, trainers
    from transformers import PreTrainedTokenizerFast

    tok = Tokenizer(models.BPE(unk_token="<unk>"))
    tok.pre_tokenizer = pre_tokenizers.Metaspace(replacement="▁", prepend_scheme="first")
    tok.decoder = decoders.Metaspace(replacement="▁", prepend_scheme="first")
    tok.train_from_iterator(texts, trainers.BpeTrainer(vocab_size=400, special_tokens=["<unk>", "<s>", "</s>"], initial_alphabet=["▁"]))
    fast = PreTrainedTokenizerFast(tokenizer_object=tok, bos_token="<s>", eos_token="</s>", unk_token="<unk>")
    fast.add_special_tokens({"pad_token": "<PAD>"})
    return fast


def write_snapshot(folder: Path, seed: int = 0) -> Path:
    """A tiny OpenVLA snapshot in the released layout (several shards), random weights."""
    from transformers import LlamaConfig

    rng = np.random.default_rng(seed)  # enough distinct words for a 400-token vocabulary (above the 256 bins)
    words = ["".join(rng.choice(list("abcdefghijklmnopqrstuvwxyz"), size=rng.integers(3, 9))) for _ in range(600)]
    tok = llama_style_tokenizer(
        [
            "In: What action should the robot take to pick up the black bowl?\nOut:",
            "move the dot to the blue square",
            "place it on the plate",
            " ".join(words),
        ]
        * 5
    )
    rows = -(-(len(tok) + 1) // 64) * 64  # OpenVLA pads the embedding to a multiple of 64, past <PAD>
    text = {
        "vocab_size": rows,
        "hidden_size": 64,
        "intermediate_size": 172,
        "num_hidden_layers": 2,
        "num_attention_heads": 2,
        "num_key_value_heads": 2,
        "pad_token_id": len(tok) - 1,
        "rms_norm_eps": 1e-6,
    }
    torch.manual_seed(seed)
    model = build_llava(FEATURIZER, FUSED, LlamaConfig(**text, tie_word_embeddings=False), len(tok))
    with torch.no_grad():
        for p in model.parameters():  # non-trivial values everywhere (LayerScale, biases, registers)
            p.add_(torch.randn_like(p) * 0.02)
    towers = [{k: v for k, v in asdict(s).items() if k != "image_size"} for s in (FEATURIZER, FUSED)]
    config = {
        **OPENVLA_7B,
        "image_sizes": [32, 32],
        "timm_model_ids": ["tiny_dinov2", "tiny_siglip"],
        "vista_towers": towers,
        "text_config": {"model_type": "llama", **text},
        "pad_token_id": len(tok) - 1,
        "pad_to_multiple_of": 64,
        "n_action_bins": 256,
        "norm_stats": STATS,
    }
    return save_released(model, folder, config, tok, STATS, shard_bytes=200_000)


@pytest.fixture(scope="module")
def snapshot(tmp_path_factory) -> Path:
    return write_snapshot(tmp_path_factory.mktemp("snapshot") / "openvla-tiny")


def forward_logits(model, image_id, seed=1):
    torch.manual_seed(seed)
    n = FEATURIZER.patches
    ids = torch.tensor([[1] + [image_id] * n + [5, 6, 7, 8]])
    pixels = torch.randn(1, 6, 32, 32)
    with torch.no_grad():
        return model(input_ids=ids, pixel_values=pixels, attention_mask=torch.ones_like(ids)).logits


def test_a_snapshot_written_and_loaded_gives_identical_logits(snapshot, tmp_path):
    files = sorted(p.name for p in snapshot.glob("*.safetensors"))
    assert len(files) > 1 and files[0] == f"model-00001-of-{len(files):05d}.safetensors"
    index = json.loads((snapshot / "model.safetensors.index.json").read_text())
    assert set(index["weight_map"].values()) == set(files)
    from vista_exp.models.hf_tokenizer import HFTokenizer

    image_id = HFTokenizer.from_folder(snapshot).image_id
    loaded = load_released(snapshot, image_id)
    again = save_released(loaded, tmp_path / "again", json.loads((snapshot / "config.json").read_text()))
    reloaded = load_released(again, image_id)
    torch.testing.assert_close(forward_logits(loaded, image_id), forward_logits(reloaded, image_id), rtol=0, atol=0)
    original = {k: v for f in files for k, v in load_file(str(snapshot / f)).items()}
    assert all(torch.equal(original[k], v) for k, v in released_state(loaded).items())


def damaged(snapshot: Path, tmp_path: Path, change) -> Path:
    import shutil

    out = tmp_path / "damaged"
    shutil.copytree(snapshot, out)
    shard = sorted(out.glob("*.safetensors"))[0]
    tensors = load_file(str(shard))
    change(tensors)
    save_file(tensors, str(shard))
    index = json.loads((out / "model.safetensors.index.json").read_text())
    index["weight_map"] = {k: v for k, v in index["weight_map"].items() if v != shard.name}
    index["weight_map"].update({k: shard.name for k in tensors})
    (out / "model.safetensors.index.json").write_text(json.dumps(index))
    return out


@pytest.mark.parametrize("kind", ["renamed", "missing", "extra"])
def test_a_checkpoint_with_a_wrong_key_fails_naming_it(snapshot, tmp_path, kind):
    def change(t):
        first = sorted(t)[0]
        if kind == "renamed":
            t[first + "_renamed"] = t.pop(first)
        elif kind == "missing":
            t.pop(first)
        else:
            t["vision_backbone.featurizer.extra_token"] = torch.zeros(3)

    first = sorted(load_file(str(sorted(snapshot.glob("*.safetensors"))[0])))[0]
    with pytest.raises(VistaError) as err:
        load_released(damaged(snapshot, tmp_path, change), 1000)
    named = {"renamed": first + "_renamed", "missing": first, "extra": "vision_backbone.featurizer.extra_token"}[kind]
    assert named in str(err.value)


def test_the_snapshot_tokenizer_actions_and_statistics(snapshot):
    from vista_exp.actions.normalizer import Normalizer
    from vista_exp.actions.tokenizer import ActionTokenizer
    from vista_exp.models.hf_tokenizer import HFTokenizer
    from vista_exp.models.policy import OPENVLA_PROMPT

    tok = HFTokenizer.from_folder(snapshot)
    assert tok.vocab_size == len(tok) - 1 and tok.pad_id == len(tok) - 1 and tok.image_id == len(tok)
    ids = tok.encode(OPENVLA_PROMPT.render("Pick up the black bowl", 1))
    assert ids[-1] == tok.space_id and ids[-2] != tok.space_id  # "...\nOut:" then "▁", as OpenVLA appends 29871
    assert tok._tok.decode(ids).startswith("In: What action should the robot take to pick up the black bowl?\nOut:")
    # OpenVLA only lower-cases: a released model is prompted with the tokens it was trained on, "." included
    assert (
        OPENVLA_PROMPT.render(" Pick up the black bowl.", 1) == "In: What action should the robot take to  pick up the black bowl.?\nOut: "
    )
    openvla = ActionTokenizer(32000)
    assert openvla.first_id == 31744 and int(openvla.encode(np.array([1.0]))[0]) == 31744
    assert int(openvla.encode(np.array([-1.0]))[0]) == 31999
    unmasked = {"k": {"action": {k: v for k, v in STATS["libero_spatial_no_noops"]["action"].items() if k != "mask"}}}
    assert Normalizer.from_openvla(unmasked, "k").mask.tolist() == [True] * 7  # OpenVLA's default: all dimensions
    norm = Normalizer.from_openvla(STATS, "libero_spatial_no_noops")
    np.testing.assert_allclose(norm.unnormalize(np.array([[-1.0] * 6 + [0.5]])), [[-0.5, -0.6, -0.7, -0.1, -0.2, -0.3, 0.5]])
    with pytest.raises(VistaError, match=r"(?s)unnorm_key 'libero_goal' is not .*use one of: libero_spatial_no_noops"):
        Normalizer.from_openvla(STATS, "libero_goal")


def test_a_snapshot_is_a_policy_with_openvlas_conventions(snapshot):
    from vista_exp.models import load_policy

    vla = load_policy(snapshot, suite="libero_spatial")  # key found as libero_spatial_no_noops
    assert vla.horizon == 1 and vla.action_dim == 7 and vla.data_info["gripper"] == "openvla"
    a = vla.act([np.zeros((256, 256, 3), np.uint8)], ["pick up the black bowl"])
    assert a.shape == (1, 1, 7) and np.isfinite(a).all()


def snapshot_cfg(snapshot, *overrides):
    return compose_cfg("profile=smoke", "model=prismatic_tiny", f"model.path={snapshot}", "output_dir=/tmp/x", *overrides)


def test_lora_all_linear_reaches_the_towers_and_projector_and_merges_in_float32(snapshot):
    from vista_exp.models.backbones import build_backbone
    from vista_exp.models.hf_tokenizer import HFTokenizer
    from vista_exp.models.lora import apply_lora, merge_adapter

    tok = HFTokenizer.from_folder(snapshot)
    cfg = snapshot_cfg(snapshot, "model/lora=all_linear")
    model, spec = build_backbone(cfg.model, tok)
    assert spec.n_image_tokens == 16 and len(spec.pixel_mean) == 6 and spec.resize == "bicubic"
    base = forward_logits(model, tok.image_id)
    peft = apply_lora(model, cfg.model.lora)
    adapted = {n.split(".lora_A")[0] for n, p in peft.named_parameters() if "lora_A" in n}
    assert any("featurizer.blocks.0.attn.qkv" in n for n in adapted) and any("fused_featurizer.blocks.1.mlp.fc2" in n for n in adapted)
    assert any("multi_modal_projector.fc3" in n for n in adapted) and any(n.endswith("lm_head") for n in adapted)
    assert not any("blocks.2." in n or "attn_pool" in n for n in adapted)  # the never-run last block and pool head
    with torch.no_grad():
        for n, p in peft.named_parameters():
            if "lora_B" in n:
                p.normal_(0, 0.05)
    with peft.disable_adapter():
        torch.testing.assert_close(forward_logits(peft, tok.image_id), base, rtol=0, atol=0)
    unmerged = forward_logits(peft, tok.image_id)
    torch.testing.assert_close(forward_logits(merge_adapter(peft), tok.image_id), unmerged, rtol=0, atol=1e-5)
    lm_only = apply_lora(build_backbone(cfg.model, tok)[0], OmegaConf.load(Path(__file__).parents[1] / "conf/model/lora/lm_only.yaml"))
    assert not any("vision_tower" in n or "projector" in n for n, p in lm_only.named_parameters() if p.requires_grad)


@pytest.mark.slow
def test_every_stage_trains_on_prismatic_tiny_from_a_snapshot(snapshot, store_path, tmp_path):
    """SFT, DPO and distillation (discrete and OFT student) through vista-run's smoke profile."""
    import os
    import sys

    bin_ = Path(sys.executable).parent
    for head in ("discrete", "oft"):
        proc = clis.run(
            [
                str(bin_ / "vista-run"),
                "profile=smoke",
                "experiment=vista",
                "model=prismatic_tiny",
                f"model.path={snapshot}",
                f"head={head}",
                f"data.path={store_path}",
                "logger=csv",
                "pipeline.evaluate=false",
                f"pipeline.artifacts={tmp_path / 'artifacts'}",
                f"tracks.path={tmp_path / 'tracks'}",
                "tracks.segment_length=8",
                "tracks.segment_stride=4",
                "trainer.progress_bar=none",
                f"hydra.run.dir={tmp_path / head}",
            ],
            capture_output=True,
            text=True,
            timeout=600,
            env={**os.environ, "WANDB_MODE": "offline"},
        )
        assert proc.returncode == 0, proc.stderr[-3000:]
        pipeline = json.loads((tmp_path / head / "pipeline.json").read_text())
        assert [s["trained"] for s in pipeline["stages"]] == ([True, True, True] if head == "discrete" else [False, False, True])


@pytest.mark.parametrize("case", ["absent", "no weights", "pickle", "architecture", "tokenizer size", "truncated shard"])
def test_bad_snapshots_get_one_clear_message(snapshot, tmp_path, case):
    import shutil

    from vista_exp.models.backbones import build_backbone
    from vista_exp.models.hf_tokenizer import HFTokenizer

    folder = tmp_path / "snap"
    if case != "absent":
        shutil.copytree(snapshot, folder)
    if case in ("no weights", "pickle"):
        for f in folder.glob("model*"):
            f.unlink()
        if case == "pickle":
            torch.save({}, folder / "pytorch_model.bin")
    if case == "truncated shard":  # a cut download: the shard's header promises more than the file holds
        shard = sorted(folder.glob("model-*.safetensors"))[-1]
        shard.write_bytes(shard.read_bytes()[:5000])
    if case in ("architecture", "tokenizer size"):
        config = json.loads((folder / "config.json").read_text())
        if case == "architecture":
            config = {**config, "arch_specifier": "gelu-mlp", "model_type": "prismatic"}
        else:
            config["text_config"]["vocab_size"] = 64  # a checkpoint whose embedding is smaller than this tokenizer
        (folder / "config.json").write_text(json.dumps(config))
    needle = {
        "absent": "does not exist",
        "no weights": "no safetensors weights",
        "pickle": "pickle weights",
        "architecture": "not OpenVLA's fused DINOv2 \\+ SigLIP",
        "tokenizer size": "embedding only 64 rows",
        "truncated shard": r"model-0000\d-of-0000\d.safetensors' is not a readable safetensors file",
    }[case]
    with pytest.raises(VistaError, match=needle):
        build_backbone(snapshot_cfg(folder).model, HFTokenizer.from_folder(snapshot))


def test_parity_with_openvlas_reference_stack(tmp_path):
    """Towers, projector and LM against timm 0.9.16 + transformers 4.40.1 (tests/fixtures/make_prismatic_parity.py),
    loaded through the real key mapping: every output to 1e-5."""
    from safetensors import safe_open

    with safe_open(str(FIXTURES / "prismatic_parity.safetensors"), "pt") as f:
        config = json.loads(f.metadata()["config"])
        tensors = {k: f.get_tensor(k) for k in f.keys()}
    folder = tmp_path / "reference"
    folder.mkdir()
    save_file({k: v for k, v in tensors.items() if not k.startswith(("inputs.", "outputs."))}, str(folder / "model.safetensors"))
    (folder / "config.json").write_text(json.dumps(config))
    image_id = 401  # a padded embedding row, as OpenVLA's 32001
    model = load_released(folder, image_id).eval()
    pixels, ids = tensors["inputs.pixel_values"], tensors["inputs.input_ids"]
    tower = model.model.vision_tower
    with torch.no_grad():
        torch.testing.assert_close(tower.featurizer(pixels[:, :3]), tensors["outputs.featurizer"], rtol=0, atol=1e-5)
        torch.testing.assert_close(tower.fused_featurizer(pixels[:, 3:]), tensors["outputs.fused_featurizer"], rtol=0, atol=1e-5)
        n = tower.featurizer.spec.patches
        ours = torch.cat([ids[:, :1], torch.full((len(ids), n), image_id), ids[:, 1:]], 1)  # patches right after <s>
        logits = model(input_ids=ours, pixel_values=pixels, attention_mask=torch.ones_like(ours)).logits
    torch.testing.assert_close(logits, tensors["outputs.logits"], rtol=0, atol=1e-5)


def test_memory_estimate_counts_the_adapter_exactly_and_the_activations_closely(store_path):
    from vista_exp.data.samples import collate
    from vista_exp.models.memory import estimate, saved_activation_bytes
    from vista_exp.train import setup

    torch.manual_seed(0)
    plain = setup(compose_cfg("profile=smoke", "model=prismatic_tiny", f"data.path={store_path}", "output_dir=/tmp/x"))[0].llava
    cfg = compose_cfg("profile=smoke", "model=prismatic_tiny", "model/lora=all_linear", f"data.path={store_path}", "output_dir=/tmp/x")
    vla, dm, _ = setup(cfg)
    dm.setup()
    vla.train()
    batch = collate([dm.train_set[i] for i in range(4)], vla.tokenizer.pad_id)
    e = estimate(plain, 1, 4, batch["input_ids"].shape[1], cfg.model.lora, torch.float32)
    adapter = sum(p.numel() for n, p in vla.backbone.named_parameters() if "lora_" in n) * 4
    assert e.adapter == adapter and e.parameters == sum(p.numel() for p in plain.parameters()) * 4
    assert e.gradients == adapter and e.optimizer == 2 * adapter
    measured = saved_activation_bytes(lambda: vla.loss(batch))
    assert 0.7 < e.activations / measured < 1.3, (e.activations, measured)


def test_a_run_that_cannot_fit_is_refused_before_training(tmp_path, store_path):
    import sys

    proc = clis.run(
        [
            str(Path(sys.executable).parent / "vista-train"),
            "profile=smoke",
            "model=prismatic_tiny",
            f"data.path={store_path}",
            "data.batch_size=400000",
            "logger=csv",
            f"hydra.run.dir={tmp_path / 'run'}",
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 2 and "per device" in proc.stderr and "cap the per-device batch" in proc.stderr
    assert not (tmp_path / "run").exists()


def test_vista_eval_plans_a_released_snapshot_with_openvlas_libero_protocol(snapshot):
    from conftest import CONF
    from hydra import compose, initialize_config_dir

    from vista_exp.evaluate import plan

    def planned(*overrides):
        with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
            cfg = compose(
                config_name="eval", overrides=["eval=libero", f"policy={snapshot}", "output_dir=/tmp/x", "eval.tasks=[0]", *overrides]
            )
        return plan(cfg)

    jobs, setup = planned()
    assert setup["suite"] == "libero_spatial" and setup["horizon"] == 1
    assert setup["protocol"]["render_size"] == 256 and not setup["protocol"]["fast_render"] and setup["protocol"]["center_crop"]
    assert jobs[0].gripper == "openvla" and jobs[0].unnorm_key == "libero_spatial_no_noops" and jobs[0].max_steps == 220
    # its frames are rebuilt as its RLDS training frames were made, unless asked otherwise
    assert setup["protocol"]["image_pipeline"] == jobs[0].image_pipeline == "openvla_rlds"
    assert planned("eval.image_pipeline=policy")[0][0].image_pipeline == "policy"


def test_openvla_7b_without_a_path_says_where_the_weights_come_from(snapshot):
    from vista_exp.models.backbones import build_backbone
    from vista_exp.models.hf_tokenizer import HFTokenizer

    with pytest.raises(VistaError, match="model.path is not set"):
        build_backbone(compose_cfg("model=openvla_7b", "output_dir=/tmp/x").model, HFTokenizer.from_folder(snapshot))


def test_a_snapshot_loads_in_bfloat16_too(snapshot):
    from vista_exp.models.hf_tokenizer import HFTokenizer

    tok = HFTokenizer.from_folder(snapshot)
    model = load_released(snapshot, tok.image_id, torch.bfloat16)
    assert {p.dtype for p in model.parameters()} == {torch.bfloat16}
    logits = forward_logits(model.float(), tok.image_id)  # the bf16 weights, computed in float32 for comparison
    reference = forward_logits(load_released(snapshot, tok.image_id), tok.image_id)
    assert torch.isfinite(logits).all() and (logits - reference).abs().max() < 0.05 * reference.abs().max()


def test_a_policy_finds_its_released_base_where_it_moved_and_refuses_another(snapshot, store_path, tmp_path):
    """policy.json names its released base snapshot relative to the policy folder, with the snapshot's
    fingerprint: the pair moved together still loads; the snapshot moved alone is found by model.path
    (base_path); another snapshot in its place is refused."""
    import shutil

    from conftest import compose_named

    from vista_exp.errors import VistaError
    from vista_exp.models import load_policy
    from vista_exp.train import run as train

    hub = tmp_path / "a" / "hub"
    shutil.copytree(snapshot, hub / "snap")
    overrides = ["profile=smoke", "model=prismatic_tiny", f"model.path={hub / 'snap'}", f"data.path={store_path}"]
    train(compose_named("train", *overrides, "logger=csv", "trainer.progress_bar=none", f"output_dir={tmp_path / 'a' / 'run'}"))
    meta = json.loads((tmp_path / "a" / "run" / "policy" / "policy.json").read_text())
    assert meta["model"]["path"] == "../../hub/snap" and len(meta["base_fingerprint"]) == 64
    image = np.random.default_rng(0).integers(0, 255, (32, 32, 3), dtype=np.uint8)
    first = load_policy(tmp_path / "a" / "run" / "policy").act([image], ["pick up the cube"])
    shutil.move(tmp_path / "a", tmp_path / "b")  # the policy and its snapshot moved together
    policy = tmp_path / "b" / "run" / "policy"
    np.testing.assert_array_equal(load_policy(policy).act([image], ["pick up the cube"]), first)
    shutil.move(tmp_path / "b" / "hub" / "snap", tmp_path / "elsewhere")  # the snapshot alone
    with pytest.raises(VistaError, match="not there") as err:
        load_policy(policy)
    assert "model.path=" in err.value.fix
    np.testing.assert_array_equal(load_policy(policy, base_path=tmp_path / "elsewhere").act([image], ["pick up the cube"]), first)
    other = tmp_path / "other"
    shutil.copytree(tmp_path / "elsewhere", other)
    config = json.loads((other / "config.json").read_text())
    (other / "config.json").write_text(json.dumps({**config, "note": "another release"}))
    with pytest.raises(VistaError, match="is not the one"):
        load_policy(policy, base_path=other)


def test_a_snapshot_released_in_bf16_is_loaded_in_bf16(snapshot, tmp_path):
    """OpenVLA-7B's config.json says torch_dtype bfloat16: its 15 GB stay 15 GB on a machine without a GPU
    (float32 would need 30 GB); a config without torch_dtype keeps model.dtype's auto."""
    import shutil

    from vista_exp.models import load_policy
    from vista_exp.models.policy import snapshot_info

    released = tmp_path / "released"
    shutil.copytree(snapshot, released)
    config = json.loads((released / "config.json").read_text())
    (released / "config.json").write_text(json.dumps({**config, "torch_dtype": "bfloat16"}))
    assert snapshot_info(released, suite="libero_spatial")["model"]["dtype"] == "bfloat16"
    assert snapshot_info(snapshot, suite="libero_spatial")["model"]["dtype"] == "auto"
    vla = load_policy(released, suite="libero_spatial")
    assert {p.dtype for p in vla.llava.parameters()} == {torch.bfloat16}
    a = vla.act([np.zeros((256, 256, 3), np.uint8)], ["pick up the black bowl"])
    assert a.shape == (1, 1, 7) and np.isfinite(a).all()
