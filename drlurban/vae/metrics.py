"""Reconstruction quality per bird-view layer.

A low mean pixel error can hide lost vehicles (they cover about 1 % of the image), so the
VAE is judged layer by layer: each pixel of the input and of its reconstruction is sorted
by colour into road (gray), route (blue), other vehicles of the newest frame (full-bright
green) and the ego (full-bright red), and the intersection over union of the input's and
the reconstruction's masks is pooled over a set of images. The thresholds follow the
bird-view's default palette (drlurban.perception.birdview.BirdViewConfig): road (128, 128, 128),
route (0, 0, 255), vehicles (0, 255, 0) and ego (255, 0, 0) at brightness 1, 0.75, 0.5,
0.25 from the newest history frame to the oldest.
"""

from __future__ import annotations

import numpy as np

LAYER_GOALS = {"road": 0.9, "route": 0.8, "others": 0.6, "ego": 0.6}
NEWEST = 224  # between the newest frame's 255 and the next frame's 191


def layer_masks(images: np.ndarray) -> dict[str, np.ndarray]:
    """Boolean masks (N, H, W) of each layer, from the colours of uint8 RGB images."""
    x = np.asarray(images).astype(np.int16)
    r, g, b = x[..., 0], x[..., 1], x[..., 2]
    spread = x.max(axis=-1) - x.min(axis=-1)
    return {
        "road": (spread < 40) & (g > 80) & (g < 180),
        "route": (b > 160) & (r < 100) & (g < 100),
        "others": (g >= NEWEST) & (r < 100) & (b < 100),
        "ego": (r >= NEWEST) & (g < 100) & (b < 100),
    }


def layer_iou(originals: np.ndarray, reconstructions: np.ndarray) -> dict[str, float]:
    """Pooled IoU per layer between the originals and their reconstructions."""
    a, b = layer_masks(originals), layer_masks(reconstructions)
    out = {}
    for name in a:
        union = np.logical_or(a[name], b[name]).sum()
        out[name] = float(np.logical_and(a[name], b[name]).sum() / union) if union else float("nan")
    return out
