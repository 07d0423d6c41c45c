import numpy as np
import pytest
import torch
from omegaconf import OmegaConf
from safetensors.torch import load_file

from vista_exp.data.samples import IGNORE, collate
from vista_exp.errors import VistaError
from vista_exp.models import build_vla, load_policy, save_policy
from vista_exp.stages.sft import prompt_part


def full_forward(vla, batch):
    """Reference: transformers' own forward over the whole sequence (full-vocabulary logits everywhere)."""
    from vista_exp.models.positions import position_ids

    return vla.llava(
        input_ids=batch["input_ids"],
        pixel_values=batch["pixel_values"],
        attention_mask=batch["attention_mask"],
        position_ids=position_ids(batch["attention_mask"]),
        labels=batch["labels"],
        output_hidden_states=True,
    )


def test_action_position_loss_equals_transformers_loss(tiny, batch):
    vla, _ = tiny
    ref = full_forward(vla, batch)
    torch.testing.assert_close(vla.loss(batch), ref.loss, atol=1e-5, rtol=1e-5)


def test_chunk_logprob_and_encode_match_full_forward(tiny, batch):
    vla, _ = tiny
    ref = full_forward(vla, batch)
    m = vla.n_action_tokens
    targets = batch["labels"][:, 1:]
    logp = torch.log_softmax(ref.logits[:, :-1], -1)
    keep = targets != IGNORE
    per_token = logp[keep].gather(-1, targets[keep][:, None]).view(len(targets), -1)
    torch.testing.assert_close(vla.chunk_logprob(batch), per_token[:, :m].sum(-1), atol=1e-4, rtol=1e-5)
    latents = vla.encode(batch)
    assert latents.shape == (len(targets), m, vla.llava.config.text_config.hidden_size)
    hidden = ref.hidden_states[-1]  # post-norm last layer in transformers' Llama
    torch.testing.assert_close(latents, hidden[:, :-1][keep].view(len(targets), -1, hidden.shape[-1])[:, :m], atol=1e-5, rtol=1e-5)


def test_kv_cache_decoding_equals_recomputing_the_sequence(tiny, batch):
    vla, _ = tiny
    vla.eval()
    prompt = prompt_part(batch, vla.n_action_tokens + 1)
    fast = vla.predict_tokens(prompt)
    ids, mask = prompt["input_ids"], prompt["attention_mask"]
    for _ in range(vla.n_action_tokens):  # no cache: full forward each step
        hidden = vla.hidden_states({"input_ids": ids, "attention_mask": mask, "pixel_values": prompt["pixel_values"]})
        nxt = vla.llava.lm_head(hidden[:, -1]).argmax(-1, keepdim=True)
        ids, mask = torch.cat([ids, nxt], 1), torch.cat([mask, torch.ones_like(nxt)], 1)
    assert torch.equal(fast, ids[:, -vla.n_action_tokens :])


def test_prediction_does_not_depend_on_left_padding(tiny):
    vla, dm = tiny
    vla.eval()
    b = vla.sample_builder()
    store = dm.store
    short = b.prompt_only(store.frame(0, 0), "go", vla.prompt)
    long = b.prompt_only(store.frame(1, 0), store.attrs(1)["language"] + " now please", vla.prompt)
    alone = vla.predict_tokens(collate([short], vla.tokenizer.pad_id))
    padded = vla.predict_tokens(collate([short, long], vla.tokenizer.pad_id))
    assert torch.equal(alone[0], padded[0])


def test_overfit_one_batch_halves_the_loss(tiny, batch):
    vla, _ = tiny
    opt = torch.optim.Adam([p for p in vla.parameters() if p.requires_grad], lr=1e-3)
    first = None
    for _ in range(30):
        loss = vla.loss(batch)
        first = loss.item() if first is None else first
        opt.zero_grad()
        loss.backward()
        opt.step()
    assert loss.item() <= 0.5 * first, (first, loss.item())


def test_save_load_predict_identical(tiny, batch, tmp_path, cfg):
    vla, _ = tiny
    vla.eval()
    path = save_policy(vla, tmp_path / "policy", cfg.model, cfg.head, cfg)
    loaded = load_policy(path)
    prompt = prompt_part(batch, vla.n_action_tokens + 1)
    np.testing.assert_array_equal(vla.predict(prompt).numpy(), loaded.predict(prompt).numpy())
    imgs = [np.zeros((40, 40, 3), np.uint8), np.full((40, 40, 3), 200, np.uint8)]
    a = loaded.act(imgs, ["move the dot to the red square"] * 2)
    assert a.shape == (2, vla.horizon, vla.action_dim) and a.dtype == np.float32
    assert sorted(p.name for p in path.iterdir()) == [
        "config.yaml",
        "model.safetensors",
        "normalizer.json",
        "policy.json",
        "tokenizer.json",
        "tokenizer_meta.json",
    ]


def test_lora_trains_and_saves_only_the_adapter(tiny, batch, tmp_path, cfg):
    vla, _ = tiny
    from conftest import compose_cfg

    model_cfg = compose_cfg("profile=smoke", "model/lora=lm_only", "output_dir=x").model
    torch.manual_seed(0)
    lvla = build_vla(model_cfg, cfg.head, vla.tokenizer, vla.normalizer, vla.horizon, vla.prompt)
    trainable = [n for n, p in lvla.named_parameters() if p.requires_grad]
    assert trainable and all("lora_" in n and "language_model" in n for n in trainable)
    targeted = {n.split(".lora_")[0].rsplit(".", 1)[-1] for n in trainable}
    assert targeted == {"q_proj", "k_proj", "v_proj", "o_proj", "gate_proj", "up_proj", "down_proj"}
    peft_cfg = lvla.backbone.peft_config["default"]
    assert (peft_cfg.r, peft_cfg.lora_alpha, peft_cfg.lora_dropout) == (32, 16, 0.0)
    opt = torch.optim.Adam([p for p in lvla.parameters() if p.requires_grad], lr=1e-3)
    for _ in range(3):
        loss = lvla.loss(batch)
        opt.zero_grad()
        loss.backward()
        opt.step()
    lvla.eval()
    path = save_policy(lvla, tmp_path / "lora_policy", model_cfg, cfg.head)
    assert all("lora_" in k for k in load_file(str(path / "model.safetensors")))
    # the random base is rebuilt from config, so only a pretrained backbone makes adapter-only policies portable
    assert model_cfg.name == "tiny"


def test_a_stage_policy_loads_with_its_adapter_merged_and_acts_as_the_unmerged_one(tiny, batch, tmp_path, cfg):
    from peft import PeftModel

    vla, _ = tiny
    vla.eval()
    parent = save_policy(vla, tmp_path / "stage0", cfg.model, cfg.head, cfg)
    lora = OmegaConf.create({"r": 8, "alpha": 8, "dropout": 0.0, "target_modules": "all_linear"})
    child = load_policy(parent)
    child.new_adapter(lora)
    g = torch.Generator().manual_seed(0)
    for name, p in child.named_parameters():
        if "lora_B" in name:  # a trained adapter (a fresh one is zero and would prove nothing)
            p.data.normal_(0, 0.05, generator=g)
    path = save_policy(child, tmp_path / "stage2", cfg.model, cfg.head, cfg, parent=str(parent), adapter=lora)
    merged, kept = load_policy(path), load_policy(path, merged=False)
    assert not isinstance(merged.backbone, PeftModel) and isinstance(kept.backbone, PeftModel)
    prompt = prompt_part(batch, vla.n_action_tokens + 1)
    torch.testing.assert_close(merged.hidden_states(batch), kept.hidden_states(batch), rtol=0, atol=1e-5)
    assert torch.equal(merged.predict_tokens(prompt), kept.predict_tokens(prompt))
    assert not torch.equal(merged.predict_tokens(prompt), vla.predict_tokens(prompt))  # the adapter does act


@pytest.mark.parametrize("size", [30, 8])
def test_image_size_the_backbone_cannot_take(cfg, size):
    from vista_exp.models.backbones import tiny_spec

    with pytest.raises(VistaError, match="patch size"):
        tiny_spec(OmegaConf.merge(cfg.model, {"image_size": size}))


def test_a_bf16_adapter_merges_layer_by_layer_to_the_whole_model_float32_merge(cfg, monkeypatch):
    """merge_adapter folds each LoRA layer in float32 and casts it back, a few rows at a time: the same bytes as
    converting the whole model to float32, merging and casting back, without the whole float32 copy."""
    import copy

    from conftest import compose_cfg

    from vista_exp.models.backbones import build_backbone
    from vista_exp.models.lora import apply_lora, merge_adapter
    from vista_exp.train import setup

    torch.manual_seed(0)
    vla, _, _ = setup(cfg)
    lora = compose_cfg("profile=smoke", "model/lora=all_linear", "output_dir=/tmp/x").model.lora
    model = build_backbone(cfg.model, vla.tokenizer)[0].to(torch.bfloat16)
    peft = apply_lora(model, lora)
    with torch.no_grad():
        for name, p in peft.named_parameters():
            if "lora_" in name:  # a trained adapter, stored in bf16 with its model
                p.data = p.data.normal_(0, 0.05).to(torch.bfloat16)
    reference = copy.deepcopy(peft).float().merge_and_unload().to(torch.bfloat16).state_dict()
    monkeypatch.setattr("vista_exp.models.lora.MERGE_ROWS", 5)  # every layer in several row blocks
    merged = merge_adapter(peft).state_dict()
    assert merged.keys() == reference.keys() and all(v.dtype == torch.bfloat16 for v in merged.values() if v.is_floating_point())
    assert all(torch.equal(merged[k], reference[k]) for k in merged)
