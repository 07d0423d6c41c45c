import numpy as np
import pytest
import torch

from vista_exp.data.augment import center_crop, openvla_augment
from vista_exp.data.prompts import PromptTemplate
from vista_exp.data.samples import (
    IGNORE,
    FrameDataset,
    chunk_indices,
    collate,
    split_episodes,
)
from vista_exp.errors import VistaError


def test_chunk_indices_clamp_at_episode_end():
    np.testing.assert_array_equal(chunk_indices(0, 10, 4), [0, 1, 2, 3])
    np.testing.assert_array_equal(chunk_indices(7, 10, 4), [7, 8, 9, 9])
    np.testing.assert_array_equal(chunk_indices(9, 10, 4), [9, 9, 9, 9])
    np.testing.assert_array_equal(chunk_indices(0, 1, 3), [0, 0, 0])


def test_dataset_chunk_repeats_last_action(tiny):
    vla, dm = tiny
    ds = dm.train_set
    e = ds.episodes[0]
    actions = ds.store.actions(e)
    T = len(actions)
    chunk = ds.chunk(e, T - 3)
    np.testing.assert_array_equal(chunk[:3], actions[T - 3 :])
    np.testing.assert_array_equal(chunk[3:], np.repeat(actions[-1:], vla.horizon - 3, 0))


def test_instruction_prompt_is_the_papers_inside_openvla_wrapper():
    p = PromptTemplate()
    assert p.render("Pick up the black bowl.", 8) == "In: What 8 step actions should the robot take to pick up the black bowl?\nOut: "


@pytest.mark.parametrize("template", ["What should the robot do?", "Do {task} with {speed}"])
def test_bad_prompt_templates_are_rejected(template):
    with pytest.raises(VistaError, match="placeholder"):
        PromptTemplate(template)


def test_labels_mask_everything_but_action_tokens_and_stop(tiny):
    vla, dm = tiny
    ds = dm.train_set
    s = ds[3]
    e, t = ds.index[3]
    m = vla.n_action_tokens
    labels, ids = s["labels"], s["input_ids"]
    assert (labels[: -(m + 1)] == IGNORE).all()
    expected = vla.action_tokenizer.encode(vla.normalizer.normalize(ds.chunk(e, t))).reshape(-1)
    np.testing.assert_array_equal(labels[-(m + 1) : -1].numpy(), expected)
    assert labels[-1] == vla.tokenizer.eos_id
    assert torch.equal(ids[-(m + 1) :], labels[-(m + 1) :])
    assert ids[0] == vla.tokenizer.bos_id
    assert (ids[1 : 1 + vla.spec.n_image_tokens] == vla.tokenizer.image_id).all()


def test_collate_left_pads(tiny):
    vla, dm = tiny
    samples = [dm.train_set[0], dm.train_set[1]]
    samples[1] = {k: v for k, v in samples[1].items()}
    samples[1]["input_ids"] = samples[1]["input_ids"][2:]
    samples[1]["labels"] = samples[1]["labels"][2:]
    b = collate(samples, vla.tokenizer.pad_id)
    assert b["input_ids"].shape[1] == len(samples[0]["input_ids"])
    assert b["attention_mask"][1, :2].sum() == 0 and b["attention_mask"][1, 2:].all()
    assert (b["input_ids"][1, :2] == vla.tokenizer.pad_id).all() and (b["labels"][1, :2] == IGNORE).all()


def test_split_is_by_episode_and_seeded(tiny):
    train, val = split_episodes(20, 0.2, seed=3)
    assert len(val) == 4 and not set(train) & set(val) and sorted(train + val) == list(range(20))
    assert split_episodes(20, 0.2, seed=3) == (train, val)
    _, dm = tiny
    train_frames = {tuple(x) for x in dm.train_set.index[:, :1].tolist()}
    val_frames = {tuple(x) for x in dm.val_set.index[:, :1].tolist()}
    assert train_frames and val_frames and not train_frames & val_frames


def test_augmentation_is_seeded_and_keeps_shape():
    img = np.random.default_rng(0).integers(0, 255, (32, 32, 3), dtype=np.uint8)
    a = openvla_augment(img, np.random.default_rng(5))
    b = openvla_augment(img, np.random.default_rng(5))
    assert a.shape == img.shape and a.dtype == np.uint8
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, img)
    assert center_crop(img).shape == img.shape


def test_augmented_dataset_is_deterministic_under_seed(tiny):
    vla, dm = tiny
    ds = FrameDataset(dm.store, dm.train_episodes, vla.sample_builder(augment=True), dm.prompts.instruction, dm.camera)
    torch.manual_seed(0)
    x = ds[2]["pixel_values"]
    torch.manual_seed(0)
    assert torch.equal(x, ds[2]["pixel_values"])
    assert not torch.equal(x, dm.train_set[2]["pixel_values"])


def test_instructions_are_nfc_normalised_before_tokenising():
    from vista_exp.data.prompts import PromptTemplate
    from vista_exp.models.text_tokenizer import WordTokenizer

    composed, decomposed = "put the caf\u00e9 mug away", "put the cafe\u0301 mug away"
    template = PromptTemplate()
    assert template.render(composed, 8) == template.render(decomposed, 8)
    tok = WordTokenizer.from_texts([template.render(composed, 8)])
    assert tok.encode(template.render(decomposed, 8)) == tok.encode(template.render(composed, 8))
    assert tok.unk_id not in tok.encode(template.render(decomposed, 8))
