"""OpenVLA's RLDS frames without TensorFlow (data/rlds_images.py) against TensorFlow's own outputs on LIBERO
frames and a noise frame (tests/fixtures/make_rlds_parity.py wrote them with tensorflow-cpu), stage by stage
and end to end; and the evaluation's view of a frame under each eval.image_pipeline."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from vista_exp.data import rlds_images
from vista_exp.eval.protocol import policy_view

FIXTURE = np.load(Path(__file__).parent / "fixtures" / "rlds_parity.npz")


def levels(ours: np.ndarray, theirs: np.ndarray) -> np.ndarray:
    assert ours.shape == theirs.shape and ours.dtype == theirs.dtype == np.uint8
    return np.abs(ours.astype(np.int16) - theirs.astype(np.int16))


@pytest.mark.parametrize(
    ("stage", "source", "target"),
    [
        (rlds_images.jpeg_round_trip, "frames", "jpeg"),
        (lambda img: rlds_images.lanczos3_resize(img, 224), "jpeg", "resized"),
        (rlds_images.tf_center_crop, "resized", "cropped"),
        (lambda img: rlds_images.openvla_rlds_view(img, 224, False), "frames", "resized"),
        (lambda img: rlds_images.openvla_rlds_view(img, 224, True), "frames", "cropped"),
    ],
    ids=["jpeg", "lanczos3", "crop", "view", "view+crop"],
)
def test_each_stage_gives_tensorflows_pixels(stage, source, target):
    diff = levels(np.stack([stage(img) for img in FIXTURE[source]]), FIXTURE[target])
    # measured: the JPEG round trip and the crop bit for bit; the resize 4 of 752,640 values one level off
    # (float32 sums landing on .5 in another order)
    assert diff.max() <= 1 and (diff > 0).mean() <= 1e-5, (diff.max(), (diff > 0).mean())


def test_the_policys_view_follows_the_pipeline():
    frame = FIXTURE["frames"][0]
    spec = SimpleNamespace(image_size=224, resize="bicubic")
    policy = SimpleNamespace(spec=spec)
    assert policy_view(frame, policy, False, "policy") is frame  # the model resizes it as in training
    rlds = policy_view(frame, policy, True, "openvla_rlds")
    assert levels(rlds, FIXTURE["cropped"][0]).max() == 0
    own = policy_view(frame, policy, True, "policy")
    assert own.shape == rlds.shape and levels(own, rlds).mean() > 1  # the two pipelines differ visibly
