"""The frames OpenVLA's released checkpoints were trained on, rebuilt from a simulator frame.

OpenVLA's RLDS training data stored each frame as a JPEG, and its data loader resized the decoded frame with
TensorFlow's `tf.image.resize(method="lanczos3", antialias=True)`. Its LIBERO evaluation rebuilds that input
from each rendered frame: a JPEG round trip at quality 95, the same resize to 224 px, and for a checkpoint
trained with augmentation, `tf.image.crop_and_resize` of the central sqrt(0.9) of each side back to 224 px.
This module computes the same pixels without TensorFlow:

- `jpeg_round_trip`: libjpeg with TensorFlow's settings: OpenCV's encoder (4:2:0 chroma, accurate integer DCT:
  TensorFlow's bytes but for the header's density), then libjpeg-turbo's decoder through simplejpeg with the fast
  integer DCT and fancy upsampling (TensorFlow's default `dct_method`; OpenCV and PIL decode with the accurate one);
- `lanczos3_resize`: TensorFlow's ScaleAndTranslate spans (kernel widened by the downscale factor, weights
  normalised per output pixel), rows first, then columns, each sum accumulated in float32 in TensorFlow's order;
- `tf_center_crop`: `crop_and_resize`'s bilinear sampling on its corner-aligned grid, with
  `convert_image_dtype`'s scaling to [0, 1] and back (x 255.5, truncated).

tests/fixtures/make_rlds_parity.py records TensorFlow's own outputs; tests/test_rlds_images.py compares.
"""

from __future__ import annotations

import math

import numpy as np

f32 = np.float32
JPEG_QUALITY = 95  # tf.image.encode_jpeg's default, which OpenVLA's evaluation keeps
CROP_AREA = 0.9  # OpenVLA's evaluation crop: this fraction of the frame's area


def jpeg_round_trip(image: np.ndarray, quality: int = JPEG_QUALITY) -> np.ndarray:
    """[H, W, 3] uint8 RGB -> the same frame after tf.image.encode_jpeg and tf.io.decode_image."""
    import cv2
    import simplejpeg

    ok, data = cv2.imencode(".jpg", cv2.cvtColor(image, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, quality])
    if not ok:
        raise RuntimeError(f"OpenCV could not encode a {image.shape} {image.dtype} frame as JPEG")
    return simplejpeg.decode_jpeg(data.tobytes(), colorspace="RGB", fastdct=True, fastupsample=False)


def lanczos3(x: np.ndarray) -> np.ndarray:
    """TensorFlow's Lanczos kernel of radius 3 on |x| (float32)."""
    pi, radius = f32(3.14159265359), f32(3.0)
    x = np.abs(x).astype(f32)
    with np.errstate(divide="ignore", invalid="ignore"):
        value = radius * np.sin(pi * x) * np.sin(pi * x / radius) / (pi * pi * x * x)
    return np.where(x > radius, f32(0), np.where(x <= f32(1e-3), f32(1), value)).astype(f32)


def lanczos3_spans(out_size: int, in_size: int) -> tuple[np.ndarray, np.ndarray]:
    """ScaleAndTranslate's spans for one axis (antialiased, no translation): starts [out] (int) and weights
    [out, span] (float32, zero past a span's end)."""
    scale = f32(out_size) / f32(in_size)
    inv_scale = f32(1.0 / float(scale))
    kernel_scale = max(inv_scale, f32(1.0))
    reach = f32(3.0) * kernel_scale
    span = min(2 * math.ceil(float(reach)) + 1, in_size)
    sample = (np.arange(out_size, dtype=f32) + f32(0.5)) * inv_scale
    starts = np.clip(np.ceil(sample - reach - f32(0.5)), 0, in_size - 1).astype(np.int64)
    ends = np.clip(np.floor(sample + reach - f32(0.5)), 0, in_size - 1).astype(np.int64) + 1
    weights = np.zeros((out_size, span), f32)
    total = np.zeros(out_size, f32)
    for k in range(span):  # in source order: the total is summed as TensorFlow sums it
        source = (starts + k).astype(f32)
        w = lanczos3((source + f32(0.5) - sample) * (f32(1.0) / kernel_scale))
        w = np.where(starts + k < ends, w, f32(0))
        weights[:, k] = w
        total = total + w
    usable = np.abs(total) >= f32(1000.0) * np.finfo(f32).tiny
    weights = np.where(usable[:, None], weights * (f32(1.0) / np.where(usable, total, f32(1)))[:, None], f32(0))
    return starts, weights.astype(f32)


def gather(image: np.ndarray, starts: np.ndarray, weights: np.ndarray, axis: int) -> np.ndarray:
    """Weighted sums along `axis` of a float32 [H, W, C] array, span position by span position (TensorFlow's order)."""
    size = image.shape[axis]
    moved = np.moveaxis(image, axis, 0)
    out = np.zeros((len(starts), *moved.shape[1:]), f32)
    for k in range(weights.shape[1]):
        # a span's weights are zero past its end, which is never past the image: clamping only keeps indices valid
        taken = moved[np.minimum(starts + k, size - 1)]
        out = out + weights[:, k].reshape(-1, *([1] * (moved.ndim - 1))) * taken
    return np.moveaxis(out, 0, axis)


def lanczos3_resize(image: np.ndarray, size: int) -> np.ndarray:
    """[H, W, C] uint8 -> [size, size, C] uint8, as tf.image.resize(lanczos3, antialias) then round, clip, cast."""
    rows = lanczos3_spans(size, image.shape[0])
    cols = lanczos3_spans(size, image.shape[1])
    out = gather(gather(image.astype(f32), *rows, axis=0), *cols, axis=1)
    return np.clip(np.round(out), 0, 255).astype(np.uint8)


def tf_center_crop(image: np.ndarray, area: float = CROP_AREA) -> np.ndarray:
    """[S, S, C] uint8 -> [S, S, C] uint8: tf.image.crop_and_resize of the central sqrt(area) box to S x S,
    on the [0, 1] floats convert_image_dtype makes, clipped and converted back as OpenVLA's evaluation does."""
    height, width = image.shape[:2]
    side = np.clip(np.sqrt(f32(area)), f32(0), f32(1))
    low = (f32(1) - side) / f32(2)
    high = low + side
    pixels = image.astype(f32) * f32(1.0 / 255)

    def grid(n_in: int, n_out: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        step = (high - low) * f32(n_in - 1) / f32(n_out - 1)
        at = low * f32(n_in - 1) + np.arange(n_out, dtype=f32) * step
        lower = np.floor(at).astype(np.int64)
        return lower, np.ceil(at).astype(np.int64), (at - lower.astype(f32)).astype(f32)

    top, bottom, y_lerp = grid(height, height)
    left, right, x_lerp = grid(width, width)
    x_lerp = x_lerp[None, :, None]
    upper = pixels[top][:, left] + (pixels[top][:, right] - pixels[top][:, left]) * x_lerp
    lower = pixels[bottom][:, left] + (pixels[bottom][:, right] - pixels[bottom][:, left]) * x_lerp
    crop = upper + (lower - upper) * y_lerp[:, None, None]
    return (np.clip(crop, f32(0), f32(1)) * f32(255.5)).astype(np.uint8)


def openvla_rlds_view(image: np.ndarray, size: int, center_crop: bool) -> np.ndarray:
    """What a released OpenVLA checkpoint is shown of a rendered frame [H, W, 3] uint8: [size, size, 3] uint8."""
    view = lanczos3_resize(jpeg_round_trip(image), size)
    return tf_center_crop(view) if center_crop else view
