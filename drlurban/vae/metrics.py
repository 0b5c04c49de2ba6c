"""Reconstruction quality: per bird-view layer, per history frame, and per vehicle.

A low mean pixel error can hide lost vehicles (they cover a few per cent of the image;
notebook 03 computes the share), so the VAE is judged layer by layer: each pixel of the
input and of its reconstruction is sorted by colour into road (gray), route (blue), other
vehicles of the newest frame (full-bright green) and the ego (full-bright red), and the
intersection over union of the input's and the reconstruction's masks is pooled over a set
of images (`layer_iou`). The thresholds follow the bird-view's default palette
(drlurban.perception.birdview.BirdViewConfig): road (128, 128, 128), route (0, 0, 255),
vehicles (0, 255, 0) and ego (255, 0, 0) at brightness 1, 0.75, 0.5, 0.25 from the newest
history frame to the oldest.

What the agent needs beyond pooled pixels:
- `history_iou`: does the fading history survive? The same pooled IoU for the boxes of each
  history frame, newest first, for the other vehicles and for the ego. A pixel belongs to
  frame k when its green (red) channel lies nearest to frame k's brightness and dominates
  the other two channels. Only the visible part of an older box counts (newer frames are
  drawn over it), and the edge pixels that the 256 -> 64 resize blends with the background
  fall into a dimmer frame: in the input and in the reconstruction alike.
- `vehicle_recall`: is each other vehicle still there? The vehicles of the newest frame are
  the connected components (8-connected) of its vehicle mask in the input; a vehicle counts
  as kept when the reconstruction's newest-frame vehicle mask covers at least half of its
  pixels. Boxes that touch merge into one component and count as one vehicle. Reported by
  distance from the ego (its centre, `BirdViewConfig.ego_anchor`, to the component's
  centroid, in metres at 1.6 px/m) in bands, and separately for the vehicles on the route
  ahead within 20 m: centroid above the ego's (the ego heads up), and the component, grown
  by 2 px (1.25 m), touches the input's route layer (a vehicle on the route is drawn over
  it; one in the next lane keeps about 3 px, 2 m, of road between its box and the route).

`GOALS` are issue 22's goals for the VAE at the paper's budget; `LAYER_GOALS` the ones set
for the first, CPU-budget VAE (data/vae/README.md).
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from drlurban.perception.birdview import BirdViewConfig

LAYER_GOALS = {"road": 0.9, "route": 0.8, "others": 0.6, "ego": 0.6}
GOALS = {"iou": {"road": 0.95, "route": 0.9, "others": 0.75, "ego": 0.9}, "route_ahead_recall": 0.95}
NEWEST = 224  # between the newest frame's 255 and the next frame's 191

_VIEW = BirdViewConfig()
SIZE = _VIEW.size
PIXELS_PER_METRE = SIZE / _VIEW.field_of_view[0]  # 1.6
EGO_PIXEL = _VIEW.ego_anchor(SIZE)  # (x, y) = (31.5, 50.7), cv2 coordinates (pixel centres at integers)
#: Frame brightness as a channel value, newest first: 255, 191, 128, 64.
FRAME_LEVELS = tuple(float(v) for v in _VIEW.brightness(_VIEW.history_length) * 255)
DISTANCE_BANDS = (0.0, 10.0, 20.0, 30.0, math.inf)  # [m]
ROUTE_AHEAD = 20.0  # [m]
ROUTE_TOUCH = 2  # [px] a vehicle on the route touches it within this many pixels
KEPT = 0.5  # share of a vehicle's pixels the reconstruction must keep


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


def _iou(a: np.ndarray, b: np.ndarray) -> float:
    union = np.logical_or(a, b).sum()
    return float(np.logical_and(a, b).sum() / union) if union else float("nan")


def layer_iou(originals: np.ndarray, reconstructions: np.ndarray) -> dict[str, float]:
    """Pooled IoU per layer between the originals and their reconstructions."""
    a, b = layer_masks(originals), layer_masks(reconstructions)
    return {name: _iou(a[name], b[name]) for name in a}


def frame_masks(images: np.ndarray, layer: str) -> list[np.ndarray]:
    """Masks (N, H, W) of each history frame's boxes, newest first; layer "others" or "ego".

    Frame 0 is `layer_masks`' newest-frame mask; frame k > 0 takes the pixels whose green
    (others) or red (ego) value v lies between the midpoints to the neighbouring frames'
    levels (the oldest frame down to half its level) and whose other channels stay below
    0.4 v, as the newest frame's (below 100 at v >= 224).
    """
    if layer not in ("others", "ego"):
        raise ValueError(f"unknown vehicle layer {layer!r}; accepted: ['others', 'ego']")
    x = np.asarray(images).astype(np.int16)
    main = x[..., 1] if layer == "others" else x[..., 0]
    rest = np.maximum(x[..., 0] if layer == "others" else x[..., 1], x[..., 2])
    levels = FRAME_LEVELS
    masks = [layer_masks(images)[layer]]
    for k in range(1, len(levels)):
        high = (levels[k - 1] + levels[k]) / 2
        low = (levels[k] + levels[k + 1]) / 2 if k + 1 < len(levels) else levels[k] / 2
        masks.append((main >= low) & (main < high) & (rest < 0.4 * main))
    return masks


def history_iou(originals: np.ndarray, reconstructions: np.ndarray) -> dict[str, list[float]]:
    """Pooled IoU of each history frame's boxes, newest first, for "others" and "ego"."""
    out = {}
    for layer in ("others", "ego"):
        a, b = frame_masks(originals, layer), frame_masks(reconstructions, layer)
        out[layer] = [_iou(ak, bk) for ak, bk in zip(a, b)]
    return out


def vehicles(image: np.ndarray) -> list[dict]:
    """The other vehicles of the newest frame of one image (H, W, 3): for each, its `pixels`
    (a boolean mask), `distance` from the ego [m], and whether it is `on_route_ahead`
    (see the module's docstring; any distance)."""
    masks = layer_masks(np.asarray(image)[None])
    others, route = masks["others"][0], masks["route"][0]
    count, labels = cv2.connectedComponents(others.astype(np.uint8), connectivity=8)
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * ROUTE_TOUCH + 1, 2 * ROUTE_TOUCH + 1))
    out = []
    for label in range(1, count):
        pixels = labels == label
        ys, xs = np.nonzero(pixels)
        cx, cy = xs.mean(), ys.mean()
        grown = cv2.dilate(pixels.astype(np.uint8), kernel).astype(bool)
        out.append({
            "pixels": pixels,
            "distance": math.hypot(cx - EGO_PIXEL[0], cy - EGO_PIXEL[1]) / PIXELS_PER_METRE,
            "on_route_ahead": bool(cy < EGO_PIXEL[1] and (grown & route).any()),
        })
    return out


def vehicle_recall(originals: np.ndarray, reconstructions: np.ndarray) -> dict:
    """Per-vehicle recall of the newest frame: overall, by distance band, and on the route
    ahead within `ROUTE_AHEAD` m. Each entry: {"vehicles": n, "kept": k, "recall": k / n}
    (recall NaN when n = 0)."""
    kept_mask = layer_masks(reconstructions)["others"]
    bands = [f"{lo:g}-{hi:g} m" if hi < math.inf else f">= {lo:g} m"
             for lo, hi in zip(DISTANCE_BANDS[:-1], DISTANCE_BANDS[1:])]
    counts = {name: [0, 0] for name in ["all", *bands, "route_ahead"]}
    for image, kept_pixels in zip(np.asarray(originals), kept_mask):
        for vehicle in vehicles(image):
            pixels = vehicle["pixels"]
            kept = int(kept_pixels[pixels].sum() >= KEPT * pixels.sum())
            band = bands[int(np.searchsorted(DISTANCE_BANDS, vehicle["distance"], side="right")) - 1]
            names = ["all", band]
            if vehicle["on_route_ahead"] and vehicle["distance"] <= ROUTE_AHEAD:
                names.append("route_ahead")
            for name in names:
                counts[name][0] += 1
                counts[name][1] += kept
    return {
        name: {"vehicles": n, "kept": k, "recall": k / n if n else float("nan")}
        for name, (n, k) in counts.items()
    }


def report(originals: np.ndarray, reconstructions: np.ndarray) -> dict:
    """Everything above, and each of `GOALS` as met or not."""
    iou = layer_iou(originals, reconstructions)
    recall = vehicle_recall(originals, reconstructions)
    met = {f"iou {name}": bool(iou[name] >= goal) for name, goal in GOALS["iou"].items()}
    met["route_ahead_recall"] = bool(recall["route_ahead"]["recall"] >= GOALS["route_ahead_recall"])
    return {
        "images": int(len(originals)),
        "iou": iou,
        "history_iou": history_iou(originals, reconstructions),
        "vehicle_recall": recall,
        "goals": GOALS,
        "goals_met": met,
    }


def report_table(reports: dict[str, dict]):
    """Reports of `report` (or `held_out_report`) side by side, one row a measure and one
    column a name of `reports`, with a column `goal` (`GOALS`, where one is set): the held-out
    loss, the pooled IoU per layer, the IoU of each history frame (newest to oldest, as text),
    the vehicle recall per distance band and on the route ahead (as "recall (kept/vehicles)",
    four digits, so that a recall just short of its goal does not read as meeting it).
    For a notebook and `scripts/evaluate_vae.py`; ValueError for an empty `reports`."""
    import pandas as pd

    if not reports:
        raise ValueError("give at least one report (name -> the dict of metrics.report or held_out_report)")
    columns = {}
    for name, entry in reports.items():
        rows = {}
        if "loss" in entry:
            rows["held-out loss (KL + NLL)"] = f"{entry['loss']['loss']:.1f}"
        rows.update({f"IoU {layer}": f"{value:.3f}" for layer, value in entry["iou"].items()})
        rows.update({f"history IoU {layer}, newest to oldest": " / ".join(f"{v:.2f}" for v in values)
                     for layer, values in entry["history_iou"].items()})
        rows.update({f"recall {band}": f"{v['recall']:.4f} ({v['kept']}/{v['vehicles']})"  # 4 digits: 0.9499 is not 0.95
                     for band, v in entry["vehicle_recall"].items()})
        columns[name] = rows
    table = pd.DataFrame(columns)
    goals = {f"IoU {layer}": f"{goal:g}" for layer, goal in GOALS["iou"].items()}
    goals["recall route_ahead"] = f"{GOALS['route_ahead_recall']:g}"
    table["goal"] = [goals.get(measure, "") for measure in table.index]
    return table

