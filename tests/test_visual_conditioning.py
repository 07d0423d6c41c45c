"""Visual conditioning: the diffusion noise, KL per action token, one-pass teacher forcing, the callback hook."""

import numpy as np
import pytest
import torch

from vista_exp.models.visual_conditioning import (
    alpha_bar,
    diffusion_noise,
    visual_conditioning,
    visual_conditioning_stepwise,
)
from vista_exp.stages.visual_conditioning import VisualConditioningMetric


def prompt_batch(vla, dm, picks=(0, 5, 11)):
    from vista_exp.data.samples import collate
    from vista_exp.stages.sft import prompt_part

    full = collate([dm.train_set[i] for i in picks], vla.tokenizer.pad_id)
    return prompt_part(full, vla.n_action_tokens + 1)


def test_noise_matches_the_closed_form_moments():
    abar = alpha_bar()
    assert abar == pytest.approx(float(np.prod(1 - np.linspace(1e-5, 5e-3, 999))), rel=1e-9)
    x = torch.full((64, 3, 64, 64), 0.7)
    noisy = diffusion_noise(x, generator=torch.Generator().manual_seed(0))
    assert noisy.mean().item() == pytest.approx(0.7 * abar**0.5, abs=3e-3)
    assert noisy.var().item() == pytest.approx(1 - abar, rel=1e-2)
    again = diffusion_noise(x, generator=torch.Generator().manual_seed(0))
    assert torch.equal(noisy, again)


def test_vc_is_zero_for_a_model_that_ignores_the_image_and_positive_otherwise(tiny):
    vla, dm = tiny
    vla.eval()
    prompt = prompt_batch(vla, dm)
    seeing = visual_conditioning(vla, prompt, torch.Generator().manual_seed(0))
    assert seeing.shape == (3, vla.n_action_tokens) and seeing.min() >= 0 and seeing.mean() > 1e-4
    proj = vla.llava.model.multi_modal_projector.linear_2
    with torch.no_grad():  # every image maps to the same (zero) image tokens: the model is blind
        proj.weight.zero_()
        proj.bias.zero_()
    blind = visual_conditioning(vla, prompt, torch.Generator().manual_seed(0))
    assert torch.count_nonzero(blind) == 0


@pytest.mark.parametrize("support", ["full", "action_bins"])
def test_one_pass_teacher_forcing_equals_stepwise_recomputation(tiny, support):
    from vista_exp.models.visual_conditioning import sample_prefix

    vla, dm = tiny
    vla.eval()
    prompt = prompt_batch(vla, dm)
    tokens = sample_prefix(vla, prompt, torch.Generator().manual_seed(1), greedy=False)
    assert (tokens >= vla.action_tokenizer.first_id).all()  # an untrained model still draws only action bins
    noisy = diffusion_noise(prompt["pixel_values"], generator=torch.Generator().manual_seed(2))
    slow = visual_conditioning_stepwise(vla, prompt, tokens, noisy, support)
    # the one-pass function draws its own noise: feed it the same tokens and the same noise draw
    gen = torch.Generator().manual_seed(2)
    fast = visual_conditioning(vla, prompt, gen, support=support, tokens=tokens)
    torch.testing.assert_close(fast, slow, atol=1e-5, rtol=1e-4)


def test_the_metric_averages_per_token():
    metric = VisualConditioningMetric(3)
    metric.update(torch.tensor([[1.0, 2.0, 3.0]]))
    metric.update(torch.tensor([[3.0, 2.0, 1.0], [2.0, 2.0, 2.0]]))
    torch.testing.assert_close(metric.compute(), torch.tensor([2.0, 2.0, 2.0]))


def test_rhc_queries_every_execute_horizon_actions(tiny):
    from vista_exp.eval.protocol import RecedingHorizonPolicy

    vla, dm = tiny
    vla.eval()
    rhc = RecedingHorizonPolicy(vla, dm.store.attrs(0)["language"], 4)
    image = dm.store.frame(0, 0)
    chunk = vla.act([image], [dm.store.attrs(0)["language"]])[0]
    actions = [rhc(image) for _ in range(8)]
    assert rhc.control.queries == 2
    np.testing.assert_array_equal(np.stack(actions[:4]), chunk[:4])  # the chunk's first execute_horizon actions, in order


def test_vc_measured_in_the_chunks_decoding_loop_equals_the_teacher_forced_pass(tiny):
    """act_and_measure reads VC off the chunks' own decoding loop (a clean and a noised twin per measured row):
    the same chunks as act(), and the VC of the teacher-forced pass on the same noise and the same prefix."""
    from vista_exp.models.visual_conditioning import diffusion_noise, sample_prefix

    vla, dm = tiny
    vla.eval()
    images = [dm.store.frame(e, 0) for e in (0, 1, 2)]
    tasks = [dm.store.attrs(e)["language"] for e in (0, 1, 2)]
    rows = [0, 2]  # the middle observation is not measured (a blind slot in the same batch)
    chunks, vc = vla.act_and_measure(images, tasks, rows, [torch.Generator().manual_seed(s) for s in (7, 8)])
    np.testing.assert_array_equal(chunks, vla.act(images, tasks))
    batch = {k: v[rows] for k, v in vla.prompt_batch(images, tasks).items()}
    gens = [torch.Generator().manual_seed(s) for s in (7, 8)]
    noisy = diffusion_noise(batch["pixel_values"], generator=gens)  # each generator: its noise, then its prefix
    prefixes = sample_prefix(vla, batch, gens, greedy=False)
    reference = visual_conditioning(vla, batch, tokens=prefixes, noisy=noisy)
    assert vc.shape == (2, vla.n_action_tokens) and (reference > 0).any()
    torch.testing.assert_close(vc, reference, rtol=1e-4, atol=1e-5)
    _, other = vla.act_and_measure(images, tasks, rows, [torch.Generator().manual_seed(s) for s in (7, 9)])
    assert not torch.equal(other[1], vc[1]) and torch.equal(other[0], vc[0])  # each row's VC draws from its own generator


def test_vc_refuses_an_oft_policy(tiny):
    from omegaconf import OmegaConf

    from vista_exp.errors import VistaError

    vla, dm = tiny
    vla.set_head(
        OmegaConf.create(
            {
                "_target_": "vista_exp.models.heads.OFTHead",
                "name": "oft",
                "placeholder": "zero",
                "mlp": "residual",
                "hidden": None,
                "attention": "openvla_oft",
            }
        )
    )
    with pytest.raises(VistaError, match="OFT policy"):
        visual_conditioning(vla, prompt_batch(vla, dm))


def test_token_kl_is_the_papers_direction_clean_against_distorted():
    """Eq. 2: KL(pi(.|o) || pi(.|o')), the clean distribution first; by hand for p = [1/4, 3/4], q = [1/2, 1/2]."""
    import math

    from vista_exp.models.visual_conditioning import token_kl

    clean = torch.tensor([[0.0, math.log(3.0)]])
    noisy = torch.zeros(1, 2)
    want = 0.25 * math.log(0.25 / 0.5) + 0.75 * math.log(0.75 / 0.5)  # 0.1308; the reverse direction is 0.1438
    torch.testing.assert_close(token_kl(None, clean, noisy, "full"), torch.tensor([want]))
