"""Image preprocessing for ReID, in one place: resize + ImageNet normalisation, and training augmentation.

Every path into a model (the :class:`~reidmot.reid.embedder.Embedder` backends, evaluation, training) calls
:func:`preprocess_crops` / :func:`resize_crop`, so the PyTorch and ONNX backends see identical tensors and the
preprocessing always matches what the weights were trained with:

* input: ``(H, W, 3)`` uint8 **RGB** crops of any size (at least 1×1);
* resize to the model's ``input_size = (height, width)`` (default 256×128) with PIL's bilinear filter (what
  torchvision's ``Resize`` — and so Torchreid's training pipeline — uses; antialiased when shrinking; aspect
  ratio not kept, the ReID convention);
* scale to [0, 1], subtract the ImageNet mean ``(0.485, 0.456, 0.406)``, divide by the std
  ``(0.229, 0.224, 0.225)``; output ``(n, 3, H, W)`` float32, channels RGB.

Training augmentation (:class:`TrainTransform`, the strong-baseline recipe): random horizontal flip (p=0.5),
mean-colour padding by 10 px then a random crop back to the input size, and random erasing
(p=0.5, area 2–40 %, aspect 0.3–3.3, filled with the ImageNet mean, i.e. 0 after normalisation). Randomness
comes only from the ``numpy.random.Generator`` passed in, so a seeded run is reproducible.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from PIL import Image

IMAGENET_MEAN = np.array([0.485, 0.456, 0.406], dtype=np.float32)
IMAGENET_STD = np.array([0.229, 0.224, 0.225], dtype=np.float32)


def check_crop(crop, index: int = 0) -> np.ndarray:
    """Validate one crop: ``(H, W, 3)`` uint8 with ``H, W >= 1``; returns it as a contiguous array."""
    a = np.asarray(crop)
    if a.ndim != 3 or a.shape[2] != 3 or a.shape[0] < 1 or a.shape[1] < 1:
        raise ValueError(f"crop {index}: expected an (H, W, 3) RGB image, got shape {a.shape}")
    if a.dtype != np.uint8:
        raise ValueError(f"crop {index}: expected dtype uint8, got {a.dtype}")
    return np.ascontiguousarray(a)


def resize_crop(crop: np.ndarray, input_size: tuple[int, int]) -> np.ndarray:
    """Bilinear resize of a uint8 ``(H, W, 3)`` crop to ``input_size = (height, width)``."""
    h, w = input_size
    if crop.shape[0] == h and crop.shape[1] == w:
        return crop
    return np.asarray(Image.fromarray(crop).resize((int(w), int(h)), Image.BILINEAR))


def normalize_batch(batch_uint8: np.ndarray, mean=IMAGENET_MEAN, std=IMAGENET_STD) -> np.ndarray:
    """``(n, H, W, 3)`` uint8 → ``(n, 3, H, W)`` float32, ImageNet-normalised."""
    x = batch_uint8.astype(np.float32) * np.float32(1.0 / 255.0)
    x = (x - np.asarray(mean, np.float32)) / np.asarray(std, np.float32)
    return np.ascontiguousarray(x.transpose(0, 3, 1, 2))


def preprocess_crops(
    crops: Sequence[np.ndarray], input_size: tuple[int, int], mean=IMAGENET_MEAN, std=IMAGENET_STD
) -> np.ndarray:
    """The one preprocessing function: list of uint8 RGB crops → ``(n, 3, H, W)`` float32 model input."""
    h, w = input_size
    if len(crops) == 0:
        return np.zeros((0, 3, h, w), dtype=np.float32)
    batch = np.stack([resize_crop(check_crop(c, i), input_size) for i, c in enumerate(crops)])
    return normalize_batch(batch, mean, std)


@dataclass(frozen=True)
class AugmentConfig:
    """Training augmentation settings (probabilities in [0, 1], sizes in pixels of the resized crop)."""

    flip_p: float = 0.5
    pad: int = 10
    erase_p: float = 0.5
    erase_area: tuple[float, float] = (0.02, 0.4)
    erase_aspect: tuple[float, float] = (0.3, 3.3)


class TrainTransform:
    """Resize, flip, pad-and-crop (uint8) then normalise and random-erase; returns ``(3, H, W)`` float32."""

    def __init__(self, input_size: tuple[int, int], aug: AugmentConfig | None = None):
        self.input_size = tuple(input_size)
        self.aug = aug or AugmentConfig()
        self._fill = np.round(IMAGENET_MEAN * 255).astype(np.uint8)

    def __call__(self, crop: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        a = self.aug
        h, w = self.input_size
        img = resize_crop(check_crop(crop), self.input_size)
        if rng.random() < a.flip_p:
            img = img[:, ::-1]
        if a.pad > 0:
            p = a.pad
            padded = np.empty((h + 2 * p, w + 2 * p, 3), dtype=np.uint8)
            padded[:] = self._fill
            padded[p : p + h, p : p + w] = img
            y0, x0 = int(rng.integers(0, 2 * p + 1)), int(rng.integers(0, 2 * p + 1))
            img = padded[y0 : y0 + h, x0 : x0 + w]
        x = normalize_batch(np.ascontiguousarray(img)[None])[0]
        if rng.random() < a.erase_p:
            area = h * w
            for _ in range(100):
                target = rng.uniform(*a.erase_area) * area
                ar = np.exp(rng.uniform(np.log(a.erase_aspect[0]), np.log(a.erase_aspect[1])))
                eh, ew = int(round(np.sqrt(target * ar))), int(round(np.sqrt(target / ar)))
                if 0 < eh < h and 0 < ew < w:
                    y0, x0 = int(rng.integers(0, h - eh + 1)), int(rng.integers(0, w - ew + 1))
                    x[:, y0 : y0 + eh, x0 : x0 + ew] = 0.0  # the mean colour after normalisation
                    break
        return x


class EvalTransform:
    """Resize + normalise one crop (same arithmetic as :func:`preprocess_crops`); ``(3, H, W)`` float32."""

    def __init__(self, input_size: tuple[int, int]):
        self.input_size = tuple(input_size)

    def __call__(self, crop: np.ndarray, rng: np.random.Generator | None = None) -> np.ndarray:
        return preprocess_crops([crop], self.input_size)[0]
