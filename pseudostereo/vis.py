"""Pictures of disparities and errors: colour maps, the KITTI error map, mask overlays, panels, PNG output.

All functions return RGB ``uint8`` arrays of shape ``[H, W, 3]`` aligned with the view of their input
(the left view for ``disp``); inputs are numpy arrays or torch tensors, disparities ``[H, W]`` /
``[1, H, W]`` in pixels, images float ``[3, H, W]`` in ``[0, 1]`` (docs/conventions.md).

* :func:`kitti_colormap`: the KITTI devkit's disparity false colours (``writeFalseColors`` in io_disp.h),
  invalid pixels black.
* :func:`perceptual_colormap`: a perceptually uniform map (viridis, near = bright), invalid pixels black.
* :func:`error_map`: the devkit's log-colour error map (``errorImage(..., log_colors=true)``): ten tiers of
  ``min(|e| / 3 px, |e| / (5 % of d_gt))`` from blue (well inside the D1 tolerance) to red (far outside), so a
  D1 outlier is any warm colour; occluded GT pixels (``valid`` but not ``noc``) are drawn at half intensity.
* :func:`overlay_mask`: tint a mask (occlusion, holes, flank bands) over an image.
* :func:`panel` / :func:`save_panel`: left image, prediction, (GT,) error, labelled, written as PNG.
"""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from .metrics.core import to_numpy_map
from .metrics.flanks import flank_bands

__all__ = [
    "kitti_colormap",
    "perceptual_colormap",
    "colorize",
    "error_map",
    "overlay_mask",
    "image_to_uint8",
    "flank_overlay",
    "flank_figure",
    "panel",
    "save_panel",
    "write_png",
    "ERROR_TIERS",
]

# The devkit's false-colour map: (r, g, b, weight) knots (io_disp.h, writeFalseColors).
_KITTI_MAP = np.array(
    [[0, 0, 0, 114], [0, 0, 1, 185], [1, 0, 0, 114], [1, 0, 1, 174],
     [0, 1, 0, 114], [0, 1, 1, 185], [1, 1, 0, 114], [1, 1, 1, 0]], dtype=np.float64)

# The devkit's log-colour tiers (log_colormap.h): [low, high) of the normalised error, then RGB.
ERROR_TIERS = np.array(
    [[0, 0.0625, 49, 54, 149], [0.0625, 0.125, 69, 117, 180], [0.125, 0.25, 116, 173, 209],
     [0.25, 0.5, 171, 217, 233], [0.5, 1, 224, 243, 248], [1, 2, 254, 224, 144], [2, 4, 253, 174, 97],
     [4, 8, 244, 109, 67], [8, 16, 215, 48, 39], [16, 1e9, 165, 0, 38]], dtype=np.float64)


def _disp2d(x, name: str) -> np.ndarray:
    a = to_numpy_map(x, name)
    if a.shape[0] != 1:
        raise ValueError(f"{name} must be one map [H, W] or [1, H, W], got {a.shape[0]} maps")
    return a[0]


def _mask2d(x, name: str, shape) -> np.ndarray:
    m = to_numpy_map(x, name, dtype=bool)[0]
    if m.shape != shape:
        raise ValueError(f"{name} must have shape {shape} (H, W), got {m.shape}")
    return m


def _valid(d: np.ndarray, valid) -> np.ndarray:
    if valid is None:
        return np.isfinite(d) & (d >= 0)
    return _mask2d(valid, "valid", d.shape) & np.isfinite(d)


def _scale(d, v, max_disp):
    if max_disp is None or max_disp <= 1.0:  # the devkit: scale by the map's maximum, at least 1
        max_disp = max(float(d[v].max()) if v.any() else 0.0, 1.0)
    return float(max_disp)


def kitti_colormap(disp, max_disp: float | None = None, valid=None) -> np.ndarray:
    """KITTI devkit false colours of a disparity map, RGB uint8 [H, W, 3].

    Args:
        disp: [H, W] / [1, H, W] disparity in pixels. valid: bool mask (default: finite and >= 0).
        max_disp: value mapped to white; ``None`` (or <= 1, as in the devkit) = the map's maximum.
    """
    d = _disp2d(disp, "disp")
    v = _valid(d, valid)
    m = _scale(d, v, max_disp)
    val = np.clip(np.where(v, d, 0.0) / m, 0.0, 1.0)
    wts = _KITTI_MAP[:, 3]
    total = wts.sum()
    cumsum = np.concatenate([[0.0], np.cumsum(wts[:7] / total)])  # cumsum[i] = start of bin i
    inv_w = total / np.where(wts[:7] > 0, wts[:7], 1)
    # bin i = first i with val < cumsum[i+1]; the devkit reads past its table at val = 1, we use the last bin
    i = np.clip(np.searchsorted(cumsum[1:], val, side="right"), 0, 6)
    w = 1.0 - (val - cumsum[i]) * inv_w[i]
    rgb = (w[..., None] * _KITTI_MAP[i, :3] + (1.0 - w[..., None]) * _KITTI_MAP[i + 1, :3]) * 255.0
    out = np.clip(rgb, 0, 255).astype(np.uint8)  # truncation, as the devkit's (uint8_t) cast
    out[~v] = 0
    return out


def perceptual_colormap(disp, max_disp: float | None = None, valid=None) -> np.ndarray:
    """Viridis colours of a disparity map (0 = dark blue, ``max_disp`` = yellow), RGB uint8 [H, W, 3];
    invalid pixels black. ``max_disp`` as in :func:`kitti_colormap`."""
    d = _disp2d(disp, "disp")
    v = _valid(d, valid)
    m = _scale(d, v, max_disp)
    grey = np.round(np.clip(np.where(v, d, 0.0) / m, 0, 1) * 255).astype(np.uint8)
    out = cv2.cvtColor(cv2.applyColorMap(grey, cv2.COLORMAP_VIRIDIS), cv2.COLOR_BGR2RGB)
    out[~v] = 0
    return out


def colorize(disp, max_disp: float | None = None, valid=None, cmap: str = "kitti") -> np.ndarray:
    """``cmap`` = ``"kitti"`` (:func:`kitti_colormap`) or ``"viridis"`` (:func:`perceptual_colormap`)."""
    if cmap == "kitti":
        return kitti_colormap(disp, max_disp, valid)
    if cmap == "viridis":
        return perceptual_colormap(disp, max_disp, valid)
    raise ValueError(f"cmap must be 'kitti' or 'viridis', got {cmap!r}")


def error_map(pred, gt, valid=None, noc=None, dilate: bool = True) -> np.ndarray:
    """The KITTI devkit's log-colour disparity error map, RGB uint8 [H, W, 3] (left view).

    Each GT pixel gets the tier of ``min(|e| / 3, 20 |e| / |d_gt|)``; 1 is the D1 tolerance, so the warm
    tiers (from 1 up) are the D1 outliers (plus pixels exactly on the boundary), halved in intensity where the pixel is occluded (``valid & ~noc``).
    Pixels without GT are black. ``dilate=True`` paints, as the devkit does for its sparse LiDAR GT, each
    GT pixel away from the border over its 3x3 neighbourhood (later pixels in the devkit's row-major
    scan win); ``dilate=False`` colours each GT pixel alone.

    Args:
        pred, gt: [H, W] / [1, H, W] disparities in pixels. valid: GT mask (default: finite and > 0).
        noc: non-occluded GT mask or ``None`` (then nothing is drawn as occluded).
    """
    p = _disp2d(pred, "pred")
    g = _disp2d(gt, "gt")
    if p.shape != g.shape:
        raise ValueError(f"pred and gt must have the same shape, got {p.shape} and {g.shape}")
    h, w = g.shape
    v = _mask2d(valid, "valid", g.shape) if valid is not None else (np.isfinite(g) & (g > 0))
    v = v & np.isfinite(g)
    n = _mask2d(noc, "noc", g.shape) if noc is not None else np.ones_like(v)
    g0 = np.where(v, g, 0.0)
    e = np.abs(np.where(np.isfinite(p), p, 0.0) - g0)
    with np.errstate(divide="ignore", invalid="ignore"):
        rel = np.where(g0 != 0, 20.0 * e / np.abs(g0), np.inf)
    n_err = np.minimum(e / 3.0, rel)
    tier = np.clip(np.searchsorted(ERROR_TIERS[:, 1], n_err, side="right"), 0, 9)
    col = ERROR_TIERS[tier, 2:].astype(np.uint8)
    occl = v & ~n
    col[occl] = (col[occl].astype(np.float64) * 0.5).astype(np.uint8)
    out = np.zeros((h, w, 3), np.uint8)
    if not dilate:
        out[v] = col[v]
        return out
    src = v.copy()
    src[0, :] = src[-1, :] = False  # the devkit loops over v = 1 .. H-2, u = 1 .. W-2
    src[:, 0] = src[:, -1] = False
    order = np.where(src, np.arange(h)[:, None] * w + np.arange(w)[None, :], -1)  # row-major scan
    best = np.full((h, w), -1, np.int64)
    pad = np.pad(order, 1, constant_values=-1)
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            best = np.maximum(best, pad[1 + dy : 1 + dy + h, 1 + dx : 1 + dx + w])
    hit = best >= 0
    out[hit] = col[best[hit] // w, best[hit] % w]
    return out


def image_to_uint8(image) -> np.ndarray:
    """Float [3, H, W] RGB in [0, 1] (or [H, W, 3] uint8, returned as is) to RGB uint8 [H, W, 3]."""
    if hasattr(image, "detach"):
        image = image.detach().cpu().numpy()
    a = np.asarray(image)
    if a.ndim == 4 and a.shape[0] == 1:
        a = a[0]
    if a.ndim == 3 and a.shape[-1] == 3 and a.dtype == np.uint8:
        return a
    if a.ndim != 3 or a.shape[0] not in (1, 3):
        raise ValueError(f"image must be float [3, H, W] in [0, 1] or uint8 [H, W, 3], got {a.shape} {a.dtype}")
    if a.shape[0] == 1:
        a = np.repeat(a, 3, axis=0)
    return np.round(np.clip(a.transpose(1, 2, 0).astype(np.float64), 0, 1) * 255).astype(np.uint8)


def overlay_mask(image, mask, color=(255, 0, 0), alpha: float = 0.5) -> np.ndarray:
    """Tint ``mask`` (bool [H, W] / [1, H, W], True = tinted) over ``image`` in ``color`` (RGB), opacity
    ``alpha``. ``image``: float [3, H, W] in [0, 1] or RGB uint8 [H, W, 3]. Returns RGB uint8 [H, W, 3]."""
    if not 0.0 <= alpha <= 1.0:
        raise ValueError(f"alpha must be in [0, 1], got {alpha}")
    rgb = image_to_uint8(image).copy()
    m = _mask2d(mask, "mask", rgb.shape[:2])
    c = np.asarray(color, np.float64)
    rgb[m] = np.round((1 - alpha) * rgb[m] + alpha * c).astype(np.uint8)
    return rgb


def flank_overlay(image, gt, valid=None, alpha: float = 0.6) -> np.ndarray:
    """The occlusion-flank bands of ``gt`` over ``image``: left bands (hidden from the right camera) red,
    right bands (seen by both cameras) blue, pixels in both magenta. RGB uint8 [H, W, 3]."""
    g = _disp2d(gt, "gt")
    lb, rb = flank_bands(g, None if valid is None else _mask2d(valid, "valid", g.shape))
    out = overlay_mask(image, lb & ~rb, (230, 30, 30), alpha)
    out = overlay_mask(out, rb & ~lb, (30, 90, 230), alpha)
    return overlay_mask(out, lb & rb, (200, 0, 200), alpha)


def flank_figure(left, gt, valid=None, pred=None, max_disp: float | None = None) -> np.ndarray:
    """The picture of docs/metrics.md: the flank bands over the left image, the GT colours, and (with
    ``pred``) the KITTI error map of ``pred``; left bands red, right bands blue, both magenta.
    RGB uint8 [2H, W, 3] or [3H, W, 3]."""
    g = _disp2d(gt, "gt")
    grey = image_to_uint8(left).astype(np.float64) @ np.array([0.299, 0.587, 0.114])
    grey = np.repeat(np.round(grey)[..., None], 3, axis=2).astype(np.uint8)
    tiles = [_label(flank_overlay(grey, g, valid, alpha=0.7), "left image (grey) + bands: red left, blue right"),
             _label(kitti_colormap(g, max_disp, valid), "GT disparity")]
    if pred is not None:
        tiles.append(_label(error_map(pred, g, valid, dilate=False), "error of the prediction (KITTI log colours)"))
    return np.concatenate(tiles, axis=0)


def _label(tile: np.ndarray, text: str) -> np.ndarray:
    """White text on a black strip in the tile's top-left corner."""
    t = tile.copy()
    scale = max(0.35, t.shape[0] / 700.0)
    thick = 1
    (tw, th), base = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, scale, thick)
    cv2.rectangle(t, (0, 0), (min(tw + 8, t.shape[1] - 1), th + base + 6), (0, 0, 0), thickness=-1)
    cv2.putText(t, text, (4, th + 3), cv2.FONT_HERSHEY_SIMPLEX, scale, (255, 255, 255), thick, cv2.LINE_AA)
    return t


def panel(left, pred, gt=None, valid=None, noc=None, max_disp: float | None = None, cmap: str = "kitti",
          labels: bool = True, layout: str = "auto", pred_valid=None) -> np.ndarray:
    """A panel of the left image, the prediction, and (with ``gt``) the GT and the error map.

    Args:
        left: float [3, H, W] in [0, 1] (or RGB uint8 [H, W, 3]). pred: [H, W] / [1, H, W] px.
        gt, valid, noc: optional GT and its masks (as :func:`error_map`).
        max_disp: colour scale; ``None`` = the GT maximum (else the prediction's), the same for all tiles.
        layout: ``"vertical"``, ``"horizontal"`` or ``"auto"`` (vertical for images wider than 2x their height).
        pred_valid: bool mask of the pixels that held an estimate before completion; the prediction tile
            shows only those (black elsewhere), the error map shows ``pred`` as given (the scored values).
    Returns:
        RGB uint8 [n*H, W, 3] (vertical) or [H, n*W, 3].
    """
    img = image_to_uint8(left)
    p = _disp2d(pred, "pred")
    if p.shape != img.shape[:2]:
        raise ValueError(f"pred has shape {p.shape}, the left image {img.shape[:2]} (H, W)")
    g = None
    if gt is not None:
        g = _disp2d(gt, "gt")
        if g.shape != p.shape:
            raise ValueError(f"gt has shape {g.shape}, pred {p.shape}")
        gv = _mask2d(valid, "valid", g.shape) if valid is not None else (np.isfinite(g) & (g > 0))
    if max_disp is None:
        ref = (g, gv) if g is not None and gv.any() else (p, np.isfinite(p))
        max_disp = max(float(ref[0][ref[1]].max()) if ref[1].any() else 1.0, 1.0)
    pv = None if pred_valid is None else _mask2d(pred_valid, "pred_valid", p.shape)
    tiles = [("left", img), ("prediction", colorize(p, max_disp, pv, cmap))]
    if g is not None:
        tiles.append(("ground truth", colorize(g, max_disp, gv, cmap)))
        tiles.append(("error (KITTI log colours)", error_map(p, g, gv, noc, dilate=True)))
    if labels:
        tiles = [(n, _label(t, n)) for n, t in tiles]
    if layout == "auto":
        layout = "vertical" if img.shape[1] > 2 * img.shape[0] else "horizontal"
    if layout not in ("vertical", "horizontal"):
        raise ValueError(f"layout must be 'auto', 'vertical' or 'horizontal', got {layout!r}")
    return np.concatenate([t for _, t in tiles], axis=0 if layout == "vertical" else 1)


def write_png(path, rgb: np.ndarray) -> Path:
    """Write an RGB uint8 [H, W, 3] array (or grey [H, W]) as PNG; parent folders are created."""
    a = np.asarray(rgb)
    if a.dtype != np.uint8 or a.ndim not in (2, 3) or (a.ndim == 3 and a.shape[2] != 3):
        raise ValueError(f"rgb must be uint8 [H, W, 3] or [H, W], got {a.shape} {a.dtype}")
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(p), cv2.cvtColor(a, cv2.COLOR_RGB2BGR) if a.ndim == 3 else a):
        raise ValueError(f"{p}: cannot write a PNG here (check the extension and permissions)")
    return p


def save_panel(path, left, pred, gt=None, valid=None, noc=None, **kwargs) -> Path:
    # kwargs: as panel (max_disp, cmap, labels, layout, pred_valid)
    """:func:`panel` written to ``path`` as PNG. Returns the path."""
    return write_png(path, panel(left, pred, gt, valid, noc, **kwargs))
