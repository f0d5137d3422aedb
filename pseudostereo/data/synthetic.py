"""Procedural stereo scenes with exact ground truth for both views (the embedded default dataset).

A scene is a rectified stereo rig looking at a set of planar surfaces: a background plane that covers the
whole field of view and several foreground objects (ellipses, convex polygons, thin bars), each a plane in
disparity space (fronto-parallel or slanted). A plane is described in the *left* image coordinates
``(u, y)`` of its points::

    d(u, y) = a * u + b * y + c          (left-view disparity of the surface point seen at left column u)

A 3-D plane has an affine disparity in either view, so the same surface seen from the right camera has
``d_R(x, y) = (a * x + b * y + c) / (1 - a)`` at right column ``x``, and that point lies at left column
``u = x + d_R``. Shapes and textures are functions of ``(u, y)``, i.e. they are painted on the surface.

Both views are rendered from this description (ray casting, not warping): every pixel centre shades the
nearest surface along its ray, i.e. the covering surface with the largest disparity. So the ground truth is
exact for both views:

* ``disp`` / ``disp_right``: the winning surface's disparity at the pixel centre;
* ``noc`` / ``noc_right``: the pixel's surface point projects inside the other view
  (``x -+ d`` in ``[-0.5, W - 0.5)``) and no surface is in front of it along the other camera's ray there
  (tested analytically against every surface, at the continuous column, not by rounding);
* ``obj_map`` / ``obj_map_right``: 0 = background, ``k`` = k-th foreground object.

Textures are continuous functions of the surface coordinates (a periodic multi-scale value-noise atlas
sampled bilinearly, plus stripes, checkers and shading gradients), so a surface point has the same colour
in both views. Optional camera differences (per-view gain, bias, slight blur, noise) are applied after
rendering. Everything is deterministic for ``(seed, index)``.

Time per scene at 256 x 512 on one core: see docs/data.md (measured with benchmarks/bench_data.py).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import cv2
import numpy as np
import torch
from torch.utils.data import Dataset

__all__ = [
    "SyntheticConfig",
    "Surface",
    "Scene",
    "sample_scene",
    "render_scene",
    "generate_sample",
    "SyntheticStereo",
]

ATLAS_SIZE = 256  # texels per period of the texture atlas (1 texel = 1 px at texture scale 1)
ATLAS_CELLS = (2.0, 5.0, 12.0, 32.0)  # value-noise cell sizes of the atlas channels, in texels
_EPS = 1e-3  # disparity margin (px) for "strictly in front" in the occlusion test


@dataclass
class SyntheticConfig:
    """Parameters of the scene distribution.

    Attributes:
        size: (H, W) of both views in pixels.
        max_disp: largest disparity in pixels (default ``W / 4``, like KITTI's 192 at 1242 px).
        min_disp: smallest background disparity in pixels (> 0: the background is at finite depth).
        num_objects: inclusive range of the number of foreground objects.
        bar_prob, ellipse_prob: probability of a thin bar / an ellipse (the rest are convex polygons).
        slant_prob: probability that a foreground object is slanted (else fronto-parallel).
        max_slant: largest |dd/du| and |dd/dy| of a slanted object (px of disparity per px).
        bg_slant_x: largest |dd/du| of the background (its vertical slant is ground-plane-like, larger).
        outside_prob: probability that an object's centre lies beyond the left image's right border, where
            only the right camera sees it (occluders that a left-view estimate cannot know).
        weak_texture_prob: probability of a surface with weak texture (low contrast), as real walls/sky.
        camera: apply per-view camera differences (gain, bias, blur, noise).
        gain, bias: ranges of the per-view gain and bias (shared by the channels, with 2 % per-channel jitter).
        blur_prob, blur_sigma: probability and sigma range (px) of a Gaussian blur of a view.
        noise_std: range of the standard deviation of additive Gaussian noise (image units).
        quantize: round the images to 8 bits (as real images and the PNGs written by make-synthetic).
    """

    size: tuple[int, int] = (256, 512)
    max_disp: float | None = None
    min_disp: float = 1.0
    num_objects: tuple[int, int] = (6, 14)
    bar_prob: float = 0.25
    ellipse_prob: float = 0.35
    slant_prob: float = 0.5
    max_slant: float = 0.15
    bg_slant_x: float = 0.02
    outside_prob: float = 0.1
    weak_texture_prob: float = 0.1
    camera: bool = True
    gain: tuple[float, float] = (0.9, 1.1)
    bias: tuple[float, float] = (-0.03, 0.03)
    blur_prob: float = 0.3
    blur_sigma: tuple[float, float] = (0.3, 0.7)
    noise_std: tuple[float, float] = (0.0, 0.01)
    quantize: bool = True

    @property
    def disp_max(self) -> float:
        """The resolved largest disparity in pixels (``max_disp`` or ``W / 4``)."""
        return float(self.size[1] / 4.0 if self.max_disp is None else self.max_disp)

    def __post_init__(self):
        if len(self.size) != 2 or min(self.size) < 8:
            raise ValueError(f"size must be (H, W) with H, W >= 8, got {self.size}")
        self.size = (int(self.size[0]), int(self.size[1]))
        if not (0 < self.min_disp < self.disp_max):
            raise ValueError(f"need 0 < min_disp < max_disp, got min_disp={self.min_disp}, max_disp={self.disp_max}")
        lo, hi = self.num_objects
        if not (0 <= lo <= hi):
            raise ValueError(f"num_objects must be a range (lo, hi) with 0 <= lo <= hi, got {self.num_objects}")
        if not (0 <= self.max_slant < 0.5):
            raise ValueError(f"max_slant must be in [0, 0.5), got {self.max_slant}")
        if not (0 <= self.bg_slant_x < 0.5):
            raise ValueError(f"bg_slant_x must be in [0, 0.5), got {self.bg_slant_x}")


@dataclass
class Surface:
    """One planar surface of a scene, in left-image coordinates ``(u, y)`` (pixels).

    Attributes:
        plane: ``(a, b, c)`` with left-view disparity ``d = a*u + b*y + c`` (``a < 1``).
        kind: ``"background"`` (covers everything), ``"ellipse"`` or ``"polygon"`` (bars are polygons).
        ellipse: ``(cx, cy, rx, ry, theta)`` for ellipses.
        halfplanes: [K, 3] rows ``(nx, ny, off)``: inside iff ``nx*u + ny*y <= off`` for all rows (polygons).
        bbox: ``(u0, u1, y0, y1)`` bounding box of the shape in left coordinates.
        texture: texture parameters (see ``_texture_params``).
    """

    plane: tuple[float, float, float]
    kind: str
    bbox: tuple[float, float, float, float]
    ellipse: tuple[float, float, float, float, float] | None = None
    halfplanes: np.ndarray | None = None
    texture: dict = field(default_factory=dict)

    def covers(self, u: np.ndarray, y: np.ndarray) -> np.ndarray:
        """bool array (broadcast of u, y): the surface's shape contains the points ``(u, y)``."""
        if self.kind == "background":
            return np.ones(np.broadcast_shapes(np.shape(u), np.shape(y)), dtype=bool)
        if self.kind == "ellipse":
            cx, cy, rx, ry, th = self.ellipse
            du, dy = u - np.float32(cx), y - np.float32(cy)
            c, s = np.float32(np.cos(th)), np.float32(np.sin(th))
            e1 = (du * c + dy * s) * np.float32(1.0 / rx)
            e2 = (dy * c - du * s) * np.float32(1.0 / ry)
            return e1 * e1 + e2 * e2 <= 1.0
        m = None
        for nx, ny, off in self.halfplanes:
            h = u * np.float32(nx) + y * np.float32(ny) <= np.float32(off)
            m = h if m is None else (m & h)
        return m

    def disp_left(self, u, y):
        a, b, c = self.plane
        return u * np.float32(a) + y * np.float32(b) + np.float32(c)

    def disp_right(self, x, y):
        a, b, c = self.plane
        k = 1.0 / (1.0 - a)
        return x * np.float32(a * k) + y * np.float32(b * k) + np.float32(c * k)

    def right_bbox(self) -> tuple[float, float]:
        """Column range ``(x0, x1)`` of the shape in the right view (``x = u - d``, affine: exact at corners)."""
        a, b, c = self.plane
        u0, u1, y0, y1 = self.bbox
        xs = [(1 - a) * u - b * y - c for u in (u0, u1) for y in (y0, y1)]
        return min(xs), max(xs)


@dataclass
class Scene:
    """A scene description: ``surfaces[0]`` is the background; ``camera`` holds per-view image effects."""

    size: tuple[int, int]
    surfaces: list[Surface]
    atlas: np.ndarray  # float32 [ATLAS_SIZE, ATLAS_SIZE, 4], periodic, zero mean, unit std per channel
    camera: list[dict]  # one dict per view (left, right)


# ----------------------------------------------------------------------------------------------------------
# Sampling a scene
# ----------------------------------------------------------------------------------------------------------
def _atlas(rng: np.random.Generator) -> np.ndarray:
    """Periodic value-noise atlas, one channel per cell size of ATLAS_CELLS (bicubic, wraps seamlessly)."""
    p = ATLAS_SIZE
    res = np.empty((p, p, len(ATLAS_CELLS)), dtype=np.float32)
    for i, cell in enumerate(ATLAS_CELLS):
        g = max(2, int(round(p / cell)))
        grid = rng.standard_normal((g, g), dtype=np.float32)
        pad = 3
        big = np.pad(grid, pad, mode="wrap")
        s = p / g
        out = cv2.resize(big, (int(round((g + 2 * pad) * s)),) * 2, interpolation=cv2.INTER_CUBIC)
        o = int(round(pad * s))
        ch = out[o:o + p, o:o + p]
        dst = res[..., i]  # normalised straight into the atlas (no per-channel temporaries, no stack)
        np.subtract(ch, ch.mean(), out=dst)
        dst /= ch.std() + 1e-6
    return res


def _texture_params(rng: np.random.Generator, center: tuple[float, float], weak: bool) -> dict:
    th = rng.uniform(0, 2 * np.pi)
    scale = np.exp(rng.uniform(np.log(0.5), np.log(2.0)))
    aniso = np.exp(rng.uniform(-0.4, 0.4))
    sx, sy = scale * aniso, scale / aniso
    c, s = np.cos(th), np.sin(th)
    # (p, q) = R(th) diag(1/sx, 1/sy) (u - cx, y - cy) + offset
    a = np.array([[c / sx, -s / sy], [s / sx, c / sy]])
    off = rng.uniform(0, ATLAS_SIZE, size=2) - a @ np.asarray(center)
    w = rng.gamma(0.7, size=len(ATLAS_CELLS))
    w[rng.integers(len(w))] += 1.0
    w = w / np.sqrt((w ** 2).sum())
    pattern = rng.choice(4, p=[0.4, 0.25, 0.2, 0.15])  # none, stripes, checker, gradient
    period = rng.uniform(4, 40)
    c0 = rng.uniform(0.02, 0.98, size=3)
    c1 = rng.uniform(0.02, 0.98, size=3)
    if np.abs(c1 - c0).max() < 0.25:  # keep some contrast between the two colours
        c1 = np.clip(c0 + rng.choice([-1, 1], size=3) * rng.uniform(0.25, 0.5, size=3), 0, 1)
    contrast = rng.uniform(0.05, 0.15) if weak else rng.uniform(0.25, 0.5)
    return {
        "affine": np.concatenate([a, off[:, None]], axis=1).astype(np.float32),  # [2, 3]
        "weights": w.astype(np.float32),
        "pattern": int(pattern),
        "omega": float(2 * np.pi / period),
        "phase": float(rng.uniform(0, 2 * np.pi)),
        "pattern_amp": float(rng.uniform(0.15, 0.45)),
        "c0": c0.astype(np.float32),
        "c1": c1.astype(np.float32),
        "hue": rng.uniform(-0.15, 0.15, size=3).astype(np.float32),
        "contrast": float(contrast),
        "shade": (rng.uniform(-1, 1, size=2) * rng.uniform(0, 0.4) / ATLAS_SIZE).astype(np.float32),
    }


def _clamp_plane(a, b, c, bbox, lo, hi):
    """Shift/scale a plane so that its disparity over the bbox corners stays in [lo, hi]."""
    u0, u1, y0, y1 = bbox
    cu, cy = 0.5 * (u0 + u1), 0.5 * (y0 + y1)
    dc = a * cu + b * cy + c
    dc = float(np.clip(dc, lo, hi))
    for _ in range(8):
        corners = [dc + a * (u - cu) + b * (y - cy) for u in (u0, u1) for y in (y0, y1)]
        if min(corners) >= lo - 1e-6 and max(corners) <= hi + 1e-6:
            break
        a, b = a * 0.5, b * 0.5
    else:
        a, b = 0.0, 0.0
    return a, b, dc - a * cu - b * cy


def sample_scene(rng: np.random.Generator, cfg: SyntheticConfig) -> Scene:
    """Draw a scene description from the distribution ``cfg`` using ``rng``."""
    h, w = cfg.size
    dmax, dmin = cfg.disp_max, float(cfg.min_disp)

    # background: ground-plane-like vertical slant, small horizontal slant; must stay in range over the
    # region either camera sees (left columns 0 .. W + max_disp)
    d_top = rng.uniform(dmin, dmin + 0.2 * (dmax - dmin))
    if rng.random() < 0.7:
        d_bot = d_top + rng.uniform(0.0, 0.4) * (dmax - dmin)
    else:
        d_bot = d_top + rng.uniform(-0.1, 0.1) * (dmax - dmin)
    a_bg = rng.uniform(-cfg.bg_slant_x, cfg.bg_slant_x)
    b_bg = (d_bot - d_top) / h
    c_bg = d_top - a_bg * (w / 2)
    bg_box = (0.0, float(w + dmax), 0.0, float(h))
    a_bg, b_bg, c_bg = _clamp_plane(a_bg, b_bg, c_bg, bg_box, dmin, 0.7 * dmax)
    surfaces = [
        Surface(
            plane=(a_bg, b_bg, c_bg), kind="background", bbox=bg_box,
            texture=_texture_params(rng, (w / 2, h / 2), rng.random() < cfg.weak_texture_prob),
        )
    ]

    n = int(rng.integers(cfg.num_objects[0], cfg.num_objects[1] + 1))
    for _ in range(n):
        if rng.random() < cfg.outside_prob:
            cu = rng.uniform(w, w + 0.5 * dmax)
        else:
            cu = rng.uniform(-0.05 * w, 1.05 * w)
        cy = rng.uniform(-0.05 * h, 1.05 * h)
        r = rng.random()
        if r < cfg.bar_prob:
            length = rng.uniform(0.2, 1.0) * h
            width = rng.uniform(2.0, 8.0)
            th = rng.choice([0.0, np.pi / 2, rng.uniform(0, np.pi)], p=[0.4, 0.3, 0.3])
            ex, ey = np.cos(th), np.sin(th)  # along the bar
            nx, ny = -ey, ex  # across
            hp = np.array([
                [ex, ey, ex * cu + ey * cy + length / 2],
                [-ex, -ey, -(ex * cu + ey * cy) + length / 2],
                [nx, ny, nx * cu + ny * cy + width / 2],
                [-nx, -ny, -(nx * cu + ny * cy) + width / 2],
            ])
            hx = abs(ex) * length / 2 + abs(nx) * width / 2
            hy = abs(ey) * length / 2 + abs(ny) * width / 2
            surf = Surface(plane=(0, 0, 0), kind="polygon", halfplanes=hp, bbox=(cu - hx, cu + hx, cy - hy, cy + hy))
        else:
            radius = np.exp(rng.uniform(np.log(0.06), np.log(0.45))) * h
            rx, ry = radius * np.exp(rng.uniform(-0.5, 0.5)), radius * np.exp(rng.uniform(-0.5, 0.5))
            th = rng.uniform(0, np.pi)
            c, s = np.cos(th), np.sin(th)
            if r < cfg.bar_prob + cfg.ellipse_prob:
                hx = np.sqrt((rx * c) ** 2 + (ry * s) ** 2)
                hy = np.sqrt((rx * s) ** 2 + (ry * c) ** 2)
                surf = Surface(plane=(0, 0, 0), kind="ellipse", ellipse=(cu, cy, rx, ry, th),
                               bbox=(cu - hx, cu + hx, cy - hy, cy + hy))
            else:
                k = int(rng.integers(3, 8))
                ang = np.sort(rng.uniform(0, 2 * np.pi, size=k))
                if np.diff(np.concatenate([ang, ang[:1] + 2 * np.pi])).max() > 0.9 * np.pi:
                    ang = np.sort((np.arange(k) + rng.uniform(-0.3, 0.3, size=k)) * 2 * np.pi / k)
                # points on a rotated ellipse in angular order: a convex polygon
                px = cu + rx * np.cos(ang) * c - ry * np.sin(ang) * s
                py = cy + rx * np.cos(ang) * s + ry * np.sin(ang) * c
                hp = []
                for i in range(k):
                    x0, y0, x1, y1 = px[i], py[i], px[(i + 1) % k], py[(i + 1) % k]
                    nx, ny = y1 - y0, -(x1 - x0)  # outward normal for counter-clockwise order
                    hp.append([nx, ny, nx * x0 + ny * y0])
                hp = np.asarray(hp)
                surf = Surface(plane=(0, 0, 0), kind="polygon", halfplanes=hp,
                               bbox=(px.min(), px.max(), py.min(), py.max()))
        # disparity: in front of the background at the centre, skewed toward small values (depth-like)
        d_bg = a_bg * cu + b_bg * np.clip(cy, 0, h) + c_bg
        lo = min(d_bg + 2.0, dmax - 1.0)
        dc = lo + (dmax - lo) * rng.random() ** 1.5
        if rng.random() < cfg.slant_prob:
            a, b = rng.uniform(-cfg.max_slant, cfg.max_slant, size=2)
        else:
            a, b = 0.0, 0.0
        surf.plane = _clamp_plane(a, b, dc - a * cu - b * cy, surf.bbox, dmin, dmax)
        surf.texture = _texture_params(rng, (cu, cy), rng.random() < cfg.weak_texture_prob)
        surfaces.append(surf)

    camera = []
    for _ in range(2):
        # always drawn, so that camera=False gives the same scene with ideal cameras
        g = rng.uniform(*cfg.gain)
        cam = {
            "gain": (g * rng.uniform(0.98, 1.02, size=3)).astype(np.float32),
            "bias": np.float32(rng.uniform(*cfg.bias)),
            "blur": float(rng.uniform(*cfg.blur_sigma)) if rng.random() < cfg.blur_prob else 0.0,
            "noise": float(rng.uniform(*cfg.noise_std)),
            "noise_seed": int(rng.integers(2 ** 31 - 1)),
        }
        camera.append(cam if cfg.camera else {})
    return Scene(size=(h, w), surfaces=surfaces, atlas=_atlas(rng), camera=camera)


# ----------------------------------------------------------------------------------------------------------
# Rendering
# ----------------------------------------------------------------------------------------------------------
def _raycast(scene: Scene, view: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Nearest surface per pixel centre of one view.

    Returns ``(disp float32 [H, W], win int16 [H, W] surface index, u float32 left coordinate of the
    surface point)``.
    """
    h, w = scene.size
    xs = np.arange(w, dtype=np.float32)
    ys = np.arange(h, dtype=np.float32)[:, None]
    bg = scene.surfaces[0]
    right = view == "right"
    zbuf = (bg.disp_right(xs[None], ys) if right else bg.disp_left(xs[None], ys)).astype(np.float32)
    zbuf = np.array(np.broadcast_to(zbuf, (h, w)), dtype=np.float32)
    win = np.zeros((h, w), dtype=np.int16)
    for j, s in enumerate(scene.surfaces[1:], start=1):
        u0, u1, y0, y1 = s.bbox
        x0, x1 = s.right_bbox() if right else (u0, u1)
        c0, c1 = max(0, int(np.floor(x0))), min(w, int(np.ceil(x1)) + 1)
        r0, r1 = max(0, int(np.floor(y0))), min(h, int(np.ceil(y1)) + 1)
        if c0 >= c1 or r0 >= r1:
            continue
        X, Y = xs[None, c0:c1], ys[r0:r1]
        if right:
            d = s.disp_right(X, Y)
            u = X + d
        else:
            d = s.disp_left(X, Y)
            u = X
        zr = zbuf[r0:r1, c0:c1]
        m = d > zr
        m &= s.covers(u, Y)
        np.copyto(zr, d, where=m)
        np.copyto(win[r0:r1, c0:c1], np.int16(j), where=m)
    u = xs[None] + zbuf if right else xs[None]  # [H, W] right; [1, W] left (the same row for every row)
    return zbuf, win, u


def _visible_in_other(scene: Scene, view: str, disp: np.ndarray, win: np.ndarray) -> np.ndarray:
    """bool [H, W]: the pixel's surface point is inside the other view and no surface is in front of it there.

    For a left pixel (x, y) with disparity d the point is seen by the right camera at the continuous column
    ``xr = x - d``; it is occluded iff a surface k covers the right ray at ``xr`` with disparity
    ``d_k > d + eps``. Symmetrically for right pixels at left column ``x + d``. ``win`` (the surface index
    of every pixel) only narrows the search: a plane never occludes its own points.
    """
    h, w = scene.size
    xs = np.arange(w, dtype=np.float32)[None]
    sign = -1.0 if view == "left" else 1.0
    other = xs + np.float32(sign) * disp
    inside = (other >= -0.5) & (other < w - 0.5)
    occluded = np.zeros((h, w), dtype=bool)
    ys = np.arange(h, dtype=np.float32)[:, None]
    dmin, dmax = float(disp.min()), float(disp.max())
    dve = disp + _EPS  # "in front" threshold of every pixel
    for k, s in enumerate(scene.surfaces):
        if s.kind == "background":
            # dense (cheaper than gathering the foreground pixels); background pixels cannot be occluded
            # by the background plane
            dk = s.disp_right(other, ys) if view == "left" else s.disp_left(other, ys)
            bg = dk > dve
            bg &= win != 0
            occluded |= bg
            continue
        u0, u1, y0, y1 = s.bbox
        r0, r1 = max(0, int(np.floor(y0))), min(h, int(np.ceil(y1)) + 1)
        lo, hi = s.right_bbox() if view == "left" else (u0, u1)
        # columns x whose other-view column x + sign * d can fall in [lo - 1, hi + 1]
        if view == "left":
            c0, c1 = lo - 1 + dmin, hi + 1 + dmax
        else:
            c0, c1 = lo - 1 - dmax, hi + 1 - dmin
        c0, c1 = max(0, int(np.floor(c0))), min(w, int(np.ceil(c1)) + 1)
        if r0 >= r1 or c0 >= c1:
            continue
        xo = other[r0:r1, c0:c1]
        band = xo >= lo - 1
        band &= xo <= hi + 1
        rows = np.flatnonzero(band.any(axis=1))
        if rows.size == 0:
            continue
        cols = np.flatnonzero(band.any(axis=0))
        rr0, rr1, cc0, cc1 = rows[0], rows[-1] + 1, cols[0], cols[-1] + 1  # the band's box
        band = band[rr0:rr1, cc0:cc1]
        r0, r1, c0, c1 = r0 + rr0, r0 + rr1, c0 + cc0, c0 + cc1
        xo, Y, dv = other[r0:r1, c0:c1], ys[r0:r1], dve[r0:r1, c0:c1]
        if view == "left":  # other view is the right one: surface seen at right column xo
            dk = s.disp_right(xo, Y)
            u = xo + dk
        else:
            dk = s.disp_left(xo, Y)
            u = xo
        cand = dk > dv
        cand &= band
        rows = np.flatnonzero(cand.any(axis=1))
        if rows.size == 0:
            continue
        cols = np.flatnonzero(cand.any(axis=0))
        ra, rb, ca, cb = rows[0], rows[-1] + 1, cols[0], cols[-1] + 1  # the candidates' box
        cand = cand[ra:rb, ca:cb]
        cand &= s.covers(u[ra:rb, ca:cb], Y[ra:rb])
        occluded[r0 + ra:r0 + rb, c0 + ca:c0 + cb] |= cand
    return inside & ~occluded


def _view_box(s: Surface, view: str, h: int, w: int) -> tuple[int, int, int, int] | None:
    """Pixel rectangle ``(r0, r1, c0, c1)`` that can contain the surface in a view, or None if empty."""
    if s.kind == "background":
        return 0, h, 0, w
    u0, u1, y0, y1 = s.bbox
    x0, x1 = s.right_bbox() if view == "right" else (u0, u1)
    c0, c1 = max(0, int(np.floor(x0))), min(w, int(np.ceil(x1)) + 1)
    r0, r1 = max(0, int(np.floor(y0))), min(h, int(np.ceil(y1)) + 1)
    if c0 >= c1 or r0 >= r1:
        return None
    return r0, r1, c0, c1


def _wrap_atlas(atlas: np.ndarray) -> np.ndarray:
    """The atlas with its first 2 rows/columns repeated after the last ones ([S + 2, S + 2, 4]).

    With coordinates reduced into ``[0, S]`` by ``_atlas_coords`` every bilinear read of cv2.remap takes
    its in-bounds path, several times faster than its per-pixel BORDER_WRAP path (most texture
    coordinates lie outside one period).
    """
    return np.ascontiguousarray(np.pad(atlas, ((0, 2), (0, 2), (0, 0)), mode="wrap"))


def _atlas_coords(p: np.ndarray) -> np.ndarray:
    """Atlas coordinate ``p`` reduced into one period: ``p - S * floor(p / S)`` in float32 (new array).

    Exact for ``p >= 0`` and ``p <= -S`` (the read is bit-identical to wrapping inside cv2.remap); for
    ``p`` in ``(-S, 0)`` the sum rounds to the float32 grid of ``[0, S)`` (at most 2**-17 texel), a
    change of the texture far below the 8-bit quantum (see docs/data.md).
    """
    k = p * np.float32(1.0 / ATLAS_SIZE)
    np.floor(k, out=k)
    k *= np.float32(ATLAS_SIZE)
    return np.subtract(p, k, out=k)


_BLOCK = 32768  # pixels per block in _texture: the block's temporaries stay in the core's cache


def _texture(s: Surface, atlas_w: np.ndarray, u: np.ndarray, y: np.ndarray, out: np.ndarray | None = None
             ) -> np.ndarray:
    """``_texture_block`` over blocks of rows (same values; the temporaries of a block stay in cache)."""
    h, w = y.shape[0], u.shape[1]
    if out is None:
        out = np.empty((3, h, w), dtype=np.float32)
    step = max(1, _BLOCK // w)
    for r in range(0, h, step):
        uu = u[r:r + step] if u.shape[0] == h else u
        _texture_block(s, atlas_w, uu, y[r:r + step], out[:, r:r + step])
    return out


def _texture_block(s: Surface, atlas_w: np.ndarray, u: np.ndarray, y: np.ndarray, out: np.ndarray | None = None
                   ) -> np.ndarray:
    """Colour of the surface's texture at surface coordinates (u, y) -> float32 [3, h, w].

    ``u`` is [h, w] or [1, w] (a row shared by all rows), ``y`` [h, 1] (one value per row); ``atlas_w`` is
    ``_wrap_atlas(scene.atlas)``. The texture is a continuous function of (u, y): an affine map to atlas
    coordinates (p, q), a bilinear, periodic read of the value-noise atlas, an optional pattern, a
    two-colour mix, a hue modulation and a shading gradient. Written with in-place operations and
    row/column terms computed once; every pixel's arithmetic is the same float32 sequence as before
    (bit-identical output).
    """
    t = s.texture
    A = t["affine"]
    p = np.add(u * A[0, 0], y * A[0, 1])
    p += A[0, 2]
    q = np.add(u * A[1, 0], y * A[1, 1])
    q += A[1, 2]
    noise = cv2.remap(atlas_w, _atlas_coords(p), _atlas_coords(q), cv2.INTER_LINEAR,
                      borderMode=cv2.BORDER_REPLICATE)  # [h, w, 4], unit std; coordinates pre-wrapped
    wt = t["weights"]
    g = np.multiply(noise[..., 0], wt[0])
    tmp = np.multiply(noise[..., 1], wt[1])
    g += tmp
    np.multiply(noise[..., 2], wt[2], out=tmp)
    g += tmp
    n3 = noise[..., 3]
    np.multiply(n3, wt[3], out=tmp)
    g += tmp
    amp = np.float32(3.0 * t["pattern_amp"])
    om = np.float32(t["omega"])
    if t["pattern"] == 1:  # stripes
        np.multiply(p, om, out=tmp)
        tmp += np.float32(t["phase"])
        np.sin(tmp, out=tmp)
        tmp *= amp
        g += tmp
    elif t["pattern"] == 2:  # checkers with soft edges
        np.multiply(p, om, out=tmp)
        np.sin(tmp, out=tmp)
        tmp *= np.float32(3.0)
        t2 = np.multiply(q, om)
        t2 += np.float32(t["phase"])
        np.sin(t2, out=t2)
        tmp *= t2
        np.tanh(tmp, out=tmp)
        tmp *= amp
        g += tmp
    elif t["pattern"] == 3:  # a gradient across the surface
        np.subtract(p, A[0, 2], out=tmp)
        tmp *= om / np.float32(8.0)
        np.tanh(tmp, out=tmp)
        tmp *= amp
        g += tmp
    g *= np.float32(t["contrast"])
    g += np.float32(0.5)
    mix = np.clip(g, 0.0, 1.0, out=g)
    sh = t["shade"]
    shade = p
    shade *= sh[0]
    q *= sh[1]
    shade += q
    shade += np.float32(1.0) - sh[0] * A[0, 2] - sh[1] * A[1, 2]
    np.clip(shade, 0.5, 1.5, out=shade)
    c0, dc, hue = t["c0"], t["c1"] - t["c0"], t["hue"]
    # out[c] = (mix * dc[c] + n3 * hue[c] + c0[c]) * shade, written without temporaries per channel
    a = mix
    a *= shade
    b = np.multiply(n3, shade, out=q)
    if out is None:
        out = np.empty((3,) + p.shape, dtype=np.float32)
    for c in range(3):
        o = out[c]  # may be a strided view (a block of rows of a larger image)
        np.multiply(a, dc[c], out=o)
        np.multiply(b, hue[c], out=tmp)
        o += tmp
        np.multiply(shade, c0[c], out=tmp)
        o += tmp
    return out


def _shade(scene: Scene, view: str, win: np.ndarray, u: np.ndarray, atlas_w: np.ndarray | None = None
           ) -> np.ndarray:
    """Colour of every pixel of a view from its winning surface's texture. -> float32 [3, H, W].

    ``u`` is the left coordinate of every pixel's surface point, [H, W] (or [1, W] for the left view).
    """
    h, w = scene.size
    ys = np.arange(h, dtype=np.float32)[:, None]
    if atlas_w is None:
        atlas_w = _wrap_atlas(scene.atlas)
    img = np.empty((3, h, w), dtype=np.float32)
    _texture(scene.surfaces[0], atlas_w, u, ys, out=img)  # the background is everywhere else
    full = u.shape[0] == h
    for j, s in enumerate(scene.surfaces[1:], start=1):
        box = _view_box(s, view, h, w)
        if box is None:
            continue
        r0, r1, c0, c1 = box
        m = win[r0:r1, c0:c1] == j
        rows = np.flatnonzero(m.any(axis=1))
        if rows.size == 0:
            continue
        cols = np.flatnonzero(m.any(axis=0))
        rr0, rr1, cc0, cc1 = rows[0], rows[-1] + 1, cols[0], cols[-1] + 1  # tighten the box
        m = m[rr0:rr1, cc0:cc1]
        r0, c0 = r0 + rr0, c0 + cc0
        r1, c1 = r0 + (rr1 - rr0), c0 + (cc1 - cc0)
        uu = u[r0:r1, c0:c1] if full else u[:, c0:c1]
        col = _texture(s, atlas_w, uu, ys[r0:r1])
        reg = img[:, r0:r1, c0:c1]
        for c in range(3):
            np.copyto(reg[c], col[c], where=m)
    return img


def _camera(img: np.ndarray, cam: dict, quantize: bool) -> np.ndarray:
    """Per-view camera effects on a [3, H, W] float32 image (in place where possible), clip, 8-bit round."""
    if cam:
        if cam["blur"] > 0:
            for c in range(3):
                img[c] = cv2.GaussianBlur(img[c], (0, 0), cam["blur"], borderType=cv2.BORDER_REPLICATE)
        for c in range(3):
            img[c] *= cam["gain"][c]
        img += cam["bias"]
        if cam["noise"] > 0:
            noise = np.empty((img.shape[0] * img.shape[1], img.shape[2]), dtype=np.float32)
            cv2.setRNGSeed(cam["noise_seed"])  # OpenCV's generator: ~4x faster than numpy's normal here
            cv2.randn(noise, 0.0, cam["noise"])
            img += noise.reshape(img.shape)
    np.clip(img, 0.0, 1.0, out=img)
    if quantize:
        img *= np.float32(255.0)
        np.round(img, out=img)
        img *= np.float32(1.0 / 255.0)
    return img


def render_scene(scene: Scene, quantize: bool = True) -> dict[str, np.ndarray]:
    """Render both views and their exact ground truth.

    Returns numpy arrays: ``left``, ``right`` float32 [3, H, W] in [0, 1]; ``disp``, ``disp_right``
    float32 [H, W] (px, each aligned with its view); ``noc``, ``noc_right`` bool [H, W];
    ``obj_map``, ``obj_map_right`` int16 [H, W] (0 = background).
    """
    out = {}
    atlas_w = _wrap_atlas(scene.atlas)
    for view, suffix in (("left", ""), ("right", "_right")):
        d, win, u = _raycast(scene, view)
        img = _shade(scene, view, win, u, atlas_w)
        out[view] = _camera(img, scene.camera[0 if view == "left" else 1], quantize)
        out["disp" + suffix] = d
        out["obj_map" + suffix] = win
        out["noc" + suffix] = _visible_in_other(scene, view, d, win)
    return out


def _rng(seed: int, index: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([int(seed) & 0xFFFFFFFF, int(index)]))


def generate_sample(seed: int, index: int, cfg: SyntheticConfig | None = None) -> dict:
    """The sample dict (docs/conventions.md) of scene ``index`` of the set ``seed``; deterministic."""
    cfg = cfg or SyntheticConfig()
    scene = sample_scene(_rng(seed, index), cfg)
    r = render_scene(scene, quantize=cfg.quantize)
    h, w = cfg.size
    ones = torch.ones((1, h, w), dtype=torch.bool)
    return {
        "left": torch.from_numpy(r["left"]),
        "right": torch.from_numpy(r["right"]),
        "disp": torch.from_numpy(r["disp"])[None],
        "valid": ones,
        "noc": torch.from_numpy(r["noc"])[None],
        "disp_right": torch.from_numpy(r["disp_right"])[None],
        "valid_right": ones.clone(),
        "noc_right": torch.from_numpy(r["noc_right"])[None],
        "obj_map": torch.from_numpy(r["obj_map"].astype(np.int64))[None],
        "obj_map_right": torch.from_numpy(r["obj_map_right"].astype(np.int64))[None],
        "meta": {
            "dataset": "synthetic",
            "name": f"synthetic_s{seed}_{index:06d}",
            "size": (h, w),
            "seed": int(seed),
            "index": int(index),
            "num_objects": len(scene.surfaces) - 1,
        },
    }


class SyntheticStereo(Dataset):
    """A set of ``n`` procedural scenes generated on the fly; scene ``i`` is fixed by ``(seed, i)``.

    Args:
        n: number of scenes (the dataset's length).
        seed: seed of the set (same seed, same scenes, whatever the worker count).
        size: (H, W) in pixels (shortcut for ``config.size``).
        config: a :class:`SyntheticConfig`; keyword overrides of its fields are accepted as ``**kwargs``.
        transform: optional callable applied to each sample dict (e.g. a ``TrainPipeline``).

    Each item is the sample dict of docs/conventions.md, with every key present: ``left``, ``right``
    float32 [3, H, W]; ``disp``, ``disp_right`` float32 [1, H, W]; ``valid``, ``valid_right`` (all True),
    ``noc``, ``noc_right`` bool [1, H, W]; ``obj_map``, ``obj_map_right`` int64 [1, H, W]; ``meta``.
    """

    def __init__(self, n: int = 1000, seed: int = 0, size: tuple[int, int] | None = None,
                 config: SyntheticConfig | None = None, transform=None, **kwargs):
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            raise ValueError(f"n must be a positive int, got {n!r}")
        if isinstance(seed, bool) or not isinstance(seed, int):
            raise ValueError(f"seed must be an int, got {seed!r}")
        cfg = config or SyntheticConfig()
        unknown = set(kwargs) - {f.name for f in dataclasses.fields(SyntheticConfig)}
        if unknown:
            raise TypeError(f"unknown synthetic option(s): {sorted(unknown)}")
        if size is not None:
            kwargs["size"] = tuple(size)
        if kwargs:
            cfg = dataclasses.replace(cfg, **kwargs)
        self.n, self.seed, self.config, self.transform = n, seed, cfg, transform

    def __len__(self) -> int:
        return self.n

    def __getitem__(self, index: int) -> dict:
        if not -self.n <= index < self.n:
            raise IndexError(f"index {index} out of range for {self.n} synthetic scenes")
        index = index % self.n
        sample = generate_sample(self.seed, index, self.config)
        return self.transform(sample) if self.transform is not None else sample
