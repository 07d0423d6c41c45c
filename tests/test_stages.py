"""Stages 1 and 2: the losses, in-batch pairing, prefix sharing, the frozen reference and teacher, bad input."""

import math

import pytest
import torch
from omegaconf import OmegaConf

from vista_exp.errors import VistaError
from vista_exp.stages.losses import (
    distill_loss,
    dpo_loss,
    in_batch_rejected_index,
    other_episode_rejected_index,
)

LORA = OmegaConf.create(
    {
        "r": 32,
        "alpha": 16,
        "dropout": 0.0,
        "target_modules": r".*language_model.*\.(q_proj|k_proj|v_proj|o_proj|gate_proj|up_proj|down_proj)$",
    }
)


def test_in_batch_pairing_is_the_papers():
    assert in_batch_rejected_index(6).tolist() == [1, 0, 3, 2, 5, 4]
    with pytest.raises(VistaError, match="even batch"):
        in_batch_rejected_index(5)


def test_other_episode_pairing_never_pairs_one_episode():
    episodes = torch.tensor([3, 3, 3, 1, 1, 2])
    index = other_episode_rejected_index(episodes)
    assert all(episodes[i] != episodes[j] for i, j in enumerate(index.tolist()))
    with pytest.raises(VistaError, match="one episode"):
        other_episode_rejected_index(torch.tensor([4, 4]))


def test_dpo_loss_against_a_hand_computation():
    pc, pr, rc, rr = torch.tensor([-10.0, -3.0]), torch.tensor([-12.0, -2.0]), torch.tensor([-11.0, -3.5]), torch.tensor([-11.5, -2.5])
    loss, chosen, rejected = dpo_loss(pc, pr, rc, rr, beta=0.1)
    # sample 0: 0.1 * ((-10 + 11) - (-12 + 11.5)) = 0.15; sample 1: 0.1 * ((-3 + 3.5) - (-2 + 2.5)) = 0
    expected = (-math.log(1 / (1 + math.exp(-0.15))) - math.log(0.5)) / 2
    assert loss.item() == pytest.approx(expected, abs=1e-6)
    assert chosen.tolist() == pytest.approx([0.1, 0.05]) and rejected.tolist() == pytest.approx([-0.05, 0.05])


def test_distill_losses_on_hand_built_latents():
    s = torch.tensor([[[1.0, 0.0], [0.0, 2.0]]])
    t = torch.tensor([[[1.0, 0.0], [3.0, 0.0]]])
    assert distill_loss(s, t, "cosine").item() == pytest.approx(-0.5)  # cos 1 and cos 0
    assert distill_loss(s, t, "l2").item() == pytest.approx((0 + math.sqrt(13)) / 2)
    with pytest.raises(VistaError, match="unknown distill_loss 'kl'"):
        distill_loss(s, t, "kl")


@pytest.fixture
def stage1(tiny, batch):
    """Stage 0 (the tiny model, every weight trained) -> the Stage 1 adapter; the adapter made non-zero."""
    from vista_exp.models.lora import next_stage_adapter

    vla, dm = tiny
    vla.eval()
    for p in vla.parameters():  # frozen, as Stage 1 holds them (CPU kernels differ in the last bit for weights that need grad)
        p.requires_grad_(False)
    with torch.no_grad():
        stage0 = vla.chunk_logprob(batch)
    vla.backbone = next_stage_adapter(vla.backbone, LORA)
    torch.manual_seed(1)
    for name, p in vla.backbone.named_parameters():
        if "lora_B" in name:
            torch.nn.init.normal_(p, std=0.02)
    return vla, dm, stage0


def test_prefix_sharing_gives_the_log_probabilities_of_separate_passes(stage1, batch):
    from vista_exp.stages.track_dpo import TrackDPOModule

    vla, _, _ = stage1
    vla.double()
    batch = {k: v.double() if v.is_floating_point() else v for k, v in batch.items()}
    shared = TrackDPOModule(vla, 1e-5, prefix_sharing=True).logprobs(batch)
    separate = TrackDPOModule(vla, 1e-5, prefix_sharing=False).logprobs(batch)
    for key in shared:
        torch.testing.assert_close(shared[key], separate[key], atol=1e-5, rtol=0)
    assert not torch.allclose(shared["pi_chosen"], shared["ref_chosen"])  # the adapter matters
    # and both equal a plain forward of each completion on its own
    m = vla.n_action_tokens
    rejected = dict(
        batch,
        input_ids=torch.cat(
            [
                batch["input_ids"][:, : -(m + 1)],
                batch["input_ids"][:, -(m + 1) : -1][in_batch_rejected_index(4)],
                batch["input_ids"][:, -1:],
            ],
            1,
        ),
    )
    with torch.no_grad():
        torch.testing.assert_close(shared["pi_rejected"], vla.chunk_logprob(rejected), atol=1e-5, rtol=0)


def test_the_reference_is_stage0_exactly_and_stays_so_through_training(stage1, batch):
    from vista_exp.stages.base import previous_stage
    from vista_exp.stages.track_dpo import TrackDPOModule

    vla, _, stage0 = stage1
    with previous_stage(vla):
        assert torch.equal(vla.chunk_logprob(batch), stage0)
    module = TrackDPOModule(vla, 1e-3)
    opt = torch.optim.Adam(module.trainable_parameters(), lr=1e-3)
    frozen = {n: p.detach().clone() for n, p in vla.backbone.named_parameters() if not p.requires_grad}
    vla.train()
    for _ in range(3):
        lp = module.logprobs(batch)
        loss, _, _ = dpo_loss(lp["pi_chosen"], lp["pi_rejected"], lp["ref_chosen"], lp["ref_rejected"], 0.1)
        opt.zero_grad()
        loss.backward()
        opt.step()
    assert all(torch.equal(p, frozen[n]) for n, p in vla.backbone.named_parameters() if not p.requires_grad)
    assert vla.backbone.training  # the reference pass put the mode back
    with previous_stage(vla):
        assert torch.equal(vla.chunk_logprob(batch), stage0)
    assert not torch.allclose(module.logprobs(batch)["pi_chosen"], stage0)


def test_resident_parameters_hold_one_copy_of_the_weights(tiny):
    from vista_exp.models.lora import next_stage_adapter

    vla, _ = tiny
    base = sum(p.numel() for p in vla.parameters())
    vla.backbone = next_stage_adapter(vla.backbone, LORA)
    adapter = sum(p.numel() for n, p in vla.named_parameters() if "lora_" in n)
    assert sum(p.numel() for p in vla.parameters()) == base + adapter


def paired(batch):
    return {"plain": batch, "track": dict(batch, pixel_values=batch["pixel_values"].flip(-1))}


def test_distillation_trains_the_student_only(stage1, batch):
    from vista_exp.stages.distill import DistillModule

    vla, _, _ = stage1
    vla.train()
    module = DistillModule(vla, 1e-3, gamma=0.5)
    frozen = {n: p.detach().clone() for n, p in vla.backbone.named_parameters() if not p.requires_grad}
    teacher_before = module.teacher_latents(paired(batch)["track"])
    assert not teacher_before.requires_grad
    parts = module.losses(paired(batch))
    parts["loss"].backward()
    assert parts["distill"].item() > -1.0
    grads = {n: p.grad for n, p in vla.backbone.named_parameters()}
    assert all(g is None for n, g in grads.items() if n in frozen)
    assert any(g is not None and g.abs().sum() > 0 for n, g in grads.items() if "lora_" in n)
    torch.optim.Adam(module.trainable_parameters(), lr=1e-2).step()
    assert all(torch.equal(p, frozen[n]) for n, p in vla.backbone.named_parameters() if not p.requires_grad)
    torch.testing.assert_close(module.teacher_latents(paired(batch)["track"]), teacher_before, atol=0, rtol=0)


def test_gamma_zero_is_exactly_the_sft_loss(stage1, batch):
    from vista_exp.stages.distill import DistillModule

    vla, _, _ = stage1
    vla.eval()
    parts = DistillModule(vla, 1e-3, gamma=0.0).losses(paired(batch))
    assert torch.equal(parts["loss"], vla.loss(batch))


def test_the_stage2_loss_is_sft_plus_gamma_times_the_distillation(stage1, batch):
    from vista_exp.stages.distill import DistillModule

    vla, _, _ = stage1
    vla.eval()
    parts = DistillModule(vla, 1e-3, gamma=0.25).losses(paired(batch))
    assert parts["distill"].abs().item() > 1e-3  # a term gamma can visibly scale
    torch.testing.assert_close(parts["loss"], parts["sft"] + 0.25 * parts["distill"])
    torch.testing.assert_close(parts["sft"], vla.loss(batch))


def test_weights_that_went_nan_are_never_saved(tiny):
    from vista_exp.train import check_finite

    vla, _ = tiny
    stage = OmegaConf.create({"name": "sft"})
    from vista_exp.models.policy import trained_state

    check_finite(trained_state(vla), stage)  # finite: passes
    trained = next(p for p in vla.parameters() if p.requires_grad)
    with torch.no_grad():
        trained.view(-1)[0] = float("nan")
    with pytest.raises(VistaError, match="sft diverged: 1 trained tensors hold NaN or inf"):
        check_finite(trained_state(vla), stage)


def test_bad_stage_settings_are_refused(stage1):
    from vista_exp.stages.distill import DistillModule

    vla, _, _ = stage1
    with pytest.raises(VistaError, match="gamma=-0.1 is negative"):
        DistillModule(vla, 1e-3, gamma=-0.1)
    with pytest.raises(VistaError, match="unknown distill_loss 'kl'"):
        DistillModule(vla, 1e-3, distill="kl")


def test_stage1_without_a_stage0_policy_says_which_command_makes_one(cfg):
    from conftest import compose_named

    from vista_exp.train import setup_stage

    run = compose_named("run", "profile=smoke", f"data.path={cfg.data.path}", "output_dir=/tmp/x")
    with pytest.raises(VistaError, match="none was given") as err:
        setup_stage(run, run.stage1)
    assert "vista-run" in err.value.fix and "vista-train stage=sft" in err.value.fix


def test_stage1_validation_pairs_join_different_frames(tiny, store_path, tmp_path):
    """In dataset order, in-batch pairs would be neighbouring frames of one episode (nearly the same chunk)."""
    from conftest import CONF, compose_cfg
    from hydra import compose, initialize_config_dir

    from vista_exp.data.datamodule import open_store
    from vista_exp.tracking.annotate import run as annotate
    from vista_exp.train import build_datamodule

    tracks = tmp_path / "tracks"
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        annotate(
            compose(
                config_name="annotate",
                overrides=[
                    "data=synthetic",
                    f"data.path={store_path}",
                    "tracks.workers=1",
                    f"tracks.path={tracks}",
                    "tracks.segment_length=8",
                    "tracks.segment_stride=4",
                    "tracks.previews=0",
                ],
            )
        )
    cfg = compose_cfg(
        "profile=smoke", f"data.path={store_path}", f"tracks.path={tracks}", "output_dir=/tmp/x", "stage=track_dpo", "data.val_fraction=0.5"
    )
    dm = build_datamodule(cfg, cfg.stage, tiny[0], open_store(cfg.data))
    dm.setup()
    order = list(dm.val_dataloader().sampler)
    assert order == list(dm.val_dataloader().sampler)  # the same pairs at every validation
    assert sorted(order) == list(range(len(dm.val_set))) and order != sorted(order)
    pairs = list(zip(order[0::2], order[1::2]))
    neighbours = sum(abs(a - b) == 1 for a, b in pairs)
    assert neighbours <= len(pairs) // 4, f"{neighbours} of {len(pairs)} validation pairs are neighbouring frames"
