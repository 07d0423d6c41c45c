"""The OFT head: bidirectional action block, L1 regression, one-pass prediction, save/load, as a Stage 2 student."""

import pytest
import torch
from omegaconf import OmegaConf

OFT = OmegaConf.create(
    {
        "_target_": "vista_exp.models.heads.OFTHead",
        "name": "oft",
        "n_bins": 256,
        "placeholder": "zero",
        "mlp": "residual",
        "hidden": None,
        "attention": "openvla_oft",
    }
)
CAUSAL_PREFIX = OmegaConf.merge(OFT, {"attention": "causal_prefix"})


@pytest.fixture
def oft(tiny):
    vla, dm = tiny
    vla.set_head(OFT)
    return vla, dm


def test_causal_prefix_the_action_block_is_bidirectional_and_the_prefix_causal(oft, batch):
    vla, _ = oft
    vla.set_head(CAUSAL_PREFIX)
    vla.eval()
    lm = vla.llava.model.language_model
    m = vla.n_action_tokens
    ids, mask = batch["input_ids"][:, :-1], batch["attention_mask"][:, :-1]
    with torch.no_grad():
        base = vla.head.hidden_states(vla, ids, mask, batch["pixel_values"])

        def bump_last(module, args, kwargs):
            kwargs["inputs_embeds"] = kwargs["inputs_embeds"].clone()
            kwargs["inputs_embeds"][:, -1] += 1.0  # change only the last action placeholder
            return args, kwargs

        handle = lm.register_forward_pre_hook(bump_last, with_kwargs=True)
        changed = vla.head.hidden_states(vla, ids, mask, batch["pixel_values"])
        handle.remove()
        causal = vla.hidden_states({"input_ids": ids[:, :-m], "attention_mask": mask[:, :-m], "pixel_values": batch["pixel_values"]})
    first = -m
    assert (changed[:, first] - base[:, first]).abs().max() > 1e-4  # the first latent sees the last placeholder
    assert torch.equal(changed[:, :first], base[:, :first])  # the prefix never sees the action block
    keep = mask[:, :-m].bool()
    torch.testing.assert_close(base[:, :first][keep], causal[keep], atol=1e-5, rtol=0)  # and is the causal run's


def test_openvla_oft_mask_is_bidirectional_over_every_unpadded_position(oft):
    vla, _ = oft
    m = vla.n_action_tokens
    pad = torch.tensor([[0, 0] + [1] * (3 + m + 1), [1] * (5 + m + 1)])  # two left pads; prefix, M placeholders, stop
    allowed = vla.head.mask(vla, pad, torch.float32)[:, 0] == 0
    n = pad.shape[1]
    assert allowed[1].all()  # every position, the prefix included, sees every other
    assert allowed[0, :, 2:].all() and not allowed[0, 2:, :2].any()  # nobody attends to the padding
    assert torch.equal(allowed[0, :2, :2], torch.eye(2, dtype=torch.bool))  # padded rows see only themselves
    assert allowed.shape == (2, n, n)


def test_openvla_oft_reads_the_position_before_each_placeholder(oft, batch):
    vla, _ = oft
    vla.eval()
    m = vla.n_action_tokens
    ids, mask = batch["input_ids"], batch["attention_mask"]  # [prefix, M action tokens, stop]
    lm = vla.llava.model.language_model
    with torch.no_grad():
        hidden = vla.head.hidden_states(vla, ids, mask, batch["pixel_values"])

        def bump_last(module, args, kwargs):
            kwargs["inputs_embeds"] = kwargs["inputs_embeds"].clone()
            kwargs["inputs_embeds"][:, -2] += 1.0  # change only the last placeholder (the stop token follows it)
            return args, kwargs

        handle = lm.register_forward_pre_hook(bump_last, with_kwargs=True)
        changed = vla.head.hidden_states(vla, ids, mask, batch["pixel_values"])
        handle.remove()
        latents = vla.head.latents(vla, batch)
    torch.testing.assert_close(latents, hidden[:, -(m + 2) : -2])  # last prompt token .. the (M-1)th placeholder
    assert (changed[:, 0] - hidden[:, 0]).abs().max() > 1e-4  # even the first prefix position sees the placeholders


def test_oft_loss_falls_on_an_overfit_batch(oft, batch):
    vla, _ = oft
    vla.train()
    opt = torch.optim.Adam([p for p in vla.parameters() if p.requires_grad], lr=1e-3)
    losses = []
    for _ in range(25):
        loss = vla.loss(batch)
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(loss.item())
    assert losses[-1] < 0.5 * losses[0]


def test_predict_is_one_forward_pass(oft, batch):
    from vista_exp.stages.sft import prompt_part

    vla, _ = oft
    vla.eval()
    calls = {"lm": 0, "vision": 0}
    core = vla.llava.model
    h1 = core.language_model.register_forward_hook(lambda *a: calls.__setitem__("lm", calls["lm"] + 1))
    h2 = core.vision_tower.register_forward_hook(lambda *a: calls.__setitem__("vision", calls["vision"] + 1))
    actions = vla.predict(prompt_part(batch, vla.n_action_tokens + 1))
    h1.remove()
    h2.remove()
    assert calls == {"lm": 1, "vision": 1}
    assert actions.shape == (4, vla.horizon, vla.action_dim)


def test_save_load_round_trip_gives_identical_actions(oft, batch, cfg, tmp_path):
    from vista_exp.models import save_policy
    from vista_exp.models.policy import load_policy
    from vista_exp.stages.sft import prompt_part

    vla, _ = oft
    vla.eval()
    torch.nn.init.normal_(vla.action_head.net[-1].weight)  # not the initial head
    prompt = prompt_part(batch, vla.n_action_tokens + 1)
    before = vla.predict(prompt)
    save_policy(vla, tmp_path / "policy", cfg.model, OFT)
    loaded = load_policy(tmp_path / "policy")
    assert loaded.head.name == "oft"
    assert torch.equal(loaded.predict(prompt), before)


def test_oft_student_distils_from_the_discrete_teacher(tiny, batch):
    from vista_exp.models.lora import next_stage_adapter
    from vista_exp.stages.distill import DistillModule

    vla, _ = tiny
    lora = OmegaConf.create({"r": 8, "alpha": 16, "dropout": 0.0, "target_modules": r".*language_model.*\.(q_proj|v_proj)$"})
    vla.backbone = next_stage_adapter(vla.backbone, lora)
    with torch.no_grad():
        discrete = vla.encode(batch)
    vla.set_head(OFT)
    module = DistillModule(vla, 1e-3, gamma=0.1)
    teacher = module.teacher_latents(batch)
    torch.testing.assert_close(teacher, discrete)  # the teacher stays discrete and causal
    parts = module.losses({"plain": batch, "track": batch})
    parts["loss"].backward()
    assert vla.action_head.net[-1].weight.grad is not None  # the student's head trains
    assert parts["sft"].item() > 0 and -1 <= parts["distill"].item() <= 1
