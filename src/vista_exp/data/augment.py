"""OpenVLA's image augmentation on uint8 RGB images (numpy + OpenCV, no torchvision).

random resized crop (area 0.9, aspect 1), brightness +-0.2, contrast and saturation x[0.8, 1.2],
hue +-0.05 of the colour circle, in that order. `center_crop` is the matching evaluation transform.
"""

from __future__ import annotations

import math

import cv2
import numpy as np


def resize(img: np.ndarray, size: int, method: str = "area") -> np.ndarray:
    """[H, W, 3] uint8 -> [size, size, 3]. area: OpenCV's area (down) / bilinear (up); bicubic: PIL's antialiased
    bicubic, what OpenVLA's "resize-naive" image transform does."""
    if img.shape[0] == size and img.shape[1] == size:
        return img
    if method == "bicubic":
        from PIL import Image

        return np.asarray(Image.fromarray(img).resize((size, size), Image.Resampling.BICUBIC))
    interp = cv2.INTER_AREA if img.shape[0] > size else cv2.INTER_LINEAR
    return cv2.resize(img, (size, size), interpolation=interp)


def center_crop(img: np.ndarray, area: float = 0.9) -> np.ndarray:
    """Crop the central sqrt(area) of each side and resize back (evaluation for augmented training)."""
    h, w = img.shape[:2]
    ch, cw = round(h * math.sqrt(area)), round(w * math.sqrt(area))
    y, x = (h - ch) // 2, (w - cw) // 2
    return cv2.resize(img[y : y + ch, x : x + cw], (w, h), interpolation=cv2.INTER_LINEAR)


def openvla_augment(
    img: np.ndarray,
    rng: np.random.Generator,
    crop_area: float = 0.9,
    brightness: float = 0.2,
    contrast: tuple[float, float] = (0.8, 1.2),
    saturation: tuple[float, float] = (0.8, 1.2),
    hue: float = 0.05,
) -> np.ndarray:
    """img [H, W, 3] uint8 -> augmented [H, W, 3] uint8 of the same size."""
    h, w = img.shape[:2]
    ch, cw = round(h * math.sqrt(crop_area)), round(w * math.sqrt(crop_area))
    y, x = int(rng.integers(0, h - ch + 1)), int(rng.integers(0, w - cw + 1))
    out = cv2.resize(img[y : y + ch, x : x + cw], (w, h), interpolation=cv2.INTER_LINEAR).astype(np.float32) / 255.0
    out = out + rng.uniform(-brightness, brightness)
    mean = out.mean(axis=(0, 1), keepdims=True)
    out = (out - mean) * rng.uniform(*contrast) + mean
    hsv = cv2.cvtColor(np.clip(out, 0, 1), cv2.COLOR_RGB2HSV)  # float: H in [0, 360), S, V in [0, 1]
    hsv[..., 1] = np.clip(hsv[..., 1] * rng.uniform(*saturation), 0, 1)
    hsv[..., 0] = (hsv[..., 0] + 360.0 * rng.uniform(-hue, hue)) % 360.0
    out = cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)
    return (np.clip(out, 0, 1) * 255.0 + 0.5).astype(np.uint8)
