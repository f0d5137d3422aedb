"""Benchmark protocols: which pixels, which metrics, how images are aggregated, and the benchmark's names.

Each protocol is an accumulator: ``add(pred, sample)`` per image, ``result()`` at the end. ``sample`` is a
dict as in docs/conventions.md (``disp``, ``valid``, optionally ``noc``, ``obj_map``, ``meta``); ``pred`` is
the left-view estimate [H, W] / [1, H, W] in pixels at the GT resolution, with an optional ``pred_valid``
mask (False = no estimate there, as a KITTI PNG value 0). Missing estimates are always completed by the
KITTI devkit rule (:func:`~pseudostereo.metrics.completion.kitti_complete`) before scoring, and the density
(share of GT pixels that had an estimate) is reported, so a sparse result is never scored on fewer pixels.

``result()`` returns a JSON-ready dict::

    {"protocol": str, "rule": str (pixels and aggregation, in words), "n_images": int,
     "groups": {group: {metric: value}}, "units": {metric: "%" | "px" | "count"}, "per_image": [...]}

Rates are in percent in ``groups`` (as the benchmarks print them), fractions in ``per_image``.
"""
from __future__ import annotations

import numpy as np

from .completion import kitti_complete
from .core import d1_outliers, to_numpy_map
from .flanks import flank_sums, flank_summary

__all__ = [
    "Kitti2015Protocol",
    "Kitti2012Protocol",
    "DenseProtocol",
    "MiddleburyProtocol",
    "build_protocol",
    "PROTOCOLS",
]


def _map(x, name, dtype=np.float64):
    a = to_numpy_map(x, name, dtype=dtype)
    if a.shape[0] != 1:
        raise ValueError(f"{name} must be a single map [H, W] or [1, H, W], got {a.shape[0]} maps")
    return a[0]


def _sample_name(sample) -> str:
    meta = sample.get("meta") or {}
    return str(meta.get("name", "?"))


def _completed(pred, pred_valid, shape):
    p = _map(pred, "pred")
    if p.shape != shape:
        raise ValueError(f"pred has shape {p.shape} but the ground truth has {shape} (H, W)")
    if pred_valid is None:
        pv = np.isfinite(p) & (p >= 0)
    else:
        pv = _map(pred_valid, "pred_valid", dtype=bool)
        if pv.shape != shape:
            raise ValueError(f"pred_valid has shape {pv.shape} but the ground truth has {shape} (H, W)")
    return kitti_complete(p, pv), pv


def _pct(num, den):
    return 100.0 * num / den if den else float("nan")


def _gt(sample, key="disp"):
    if key not in sample:
        raise ValueError(f"sample {_sample_name(sample)!r} has no {key!r} (ground truth) to evaluate against")
    return _map(sample[key], key)


def _mask(sample, key, shape):
    m = _map(sample[key], key, dtype=bool)
    if m.shape != shape:
        raise ValueError(f"sample {_sample_name(sample)!r}: {key} has shape {m.shape}, disp has {shape}")
    return m


def _gt_is_noc(sample) -> bool:
    """True when the loader put the noc map in ``disp`` / ``valid`` (KITTI loaders with ``gt="noc"``,
    ``meta["gt"] == "noc"``): then there is no "All" GT to score."""
    return str((sample.get("meta") or {}).get("gt", "")) == "noc"


class _Base:
    name = "base"
    rule = ""

    def __init__(self):
        self.per_image: list[dict] = []

    def result(self) -> dict:
        raise NotImplementedError


class Kitti2015Protocol(_Base):
    """KITTI 2015 (scene flow devkit, disparity part): D1-bg / D1-fg / D1-all on All and Noc pixels.

    Pixels: "All" = GT of ``disp_occ_0`` (sample ``valid``), "Noc" = GT of ``disp_noc_0`` (sample ``noc``);
    bg / fg from ``obj_map`` (0 = background); D1 = |e| > 3 px and |e| > 5 % of d_gt, after completion.
    Aggregation: outlier and pixel counts summed over all images, divided once (pixel-weighted).
    Density = GT pixels with an original estimate / GT pixels. EPE is added (pixel-weighted) but is not a
    KITTI 2015 benchmark column. A region an image has no GT for (e.g. no ``noc`` map) is skipped for it;
    ``n_images`` per group says how many images each group covers.
    """

    name = "kitti2015"
    rule = (
        "KITTI 2015 devkit: estimates completed per row (min of the two neighbours, ends extrapolated); "
        "D1 = |e| > 3 px and |e| / d_gt > 5 %; All = disp_occ GT (valid), Noc = disp_noc GT (noc); "
        "bg/fg by obj_map (0 = background); counts summed over images and divided once (pixel-weighted); "
        "Density = GT pixels with an original estimate / GT pixels; EPE (pixel-weighted) is extra."
    )
    regions = ("bg", "fg", "all")

    def __init__(self):
        super().__init__()
        z = lambda: {r: {"n": 0, "err": 0, "n_est": 0, "abs": 0.0} for r in self.regions}  # noqa: E731
        self.acc = {"All": z(), "Noc": z()}
        self.n_images = {"All": 0, "Noc": 0}
        self.has_obj = {"All": True, "Noc": True}

    def add(self, pred, sample, pred_valid=None) -> dict:
        g = _gt(sample)
        d, pv = _completed(pred, pred_valid, g.shape)
        masks = {}
        if "valid" in sample and not _gt_is_noc(sample):
            masks["All"] = _mask(sample, "valid", g.shape)
        if "noc" in sample:
            masks["Noc"] = _mask(sample, "noc", g.shape)
        if not masks:
            raise ValueError(f"sample {_sample_name(sample)!r} has neither 'valid' nor 'noc' to evaluate on")
        obj = _map(sample["obj_map"], "obj_map", dtype=np.int64) if "obj_map" in sample else None
        e = np.abs(d - g)
        d1_map = d1_outliers(e, g)
        rec = {"name": _sample_name(sample)}
        for grp, m in masks.items():
            self.n_images[grp] += 1
            if obj is None:
                self.has_obj[grp] = False
            for r in self.regions:
                if r == "all":
                    mr = m
                elif obj is None:
                    continue
                else:
                    mr = m & ((obj == 0) if r == "bg" else (obj > 0))
                a = self.acc[grp][r]
                n, k = int(mr.sum()), int(d1_map[mr].sum())
                a["n"] += n
                a["err"] += k
                a["n_est"] += int((mr & pv).sum())
                a["abs"] += float(e[mr].sum())
                if r == "all":
                    rec[f"{grp}/D1-all"] = k / n if n else float("nan")
                    rec[f"{grp}/EPE"] = float(e[mr].sum()) / n if n else float("nan")
                    rec[f"{grp}/n"] = n
        self.per_image.append(rec)
        return rec

    def result(self) -> dict:
        groups = {}
        for grp in ("All", "Noc"):
            if not self.n_images[grp]:
                continue
            a = self.acc[grp]
            row = {}
            if self.has_obj[grp]:
                row["D1-bg"] = _pct(a["bg"]["err"], a["bg"]["n"])
                row["D1-fg"] = _pct(a["fg"]["err"], a["fg"]["n"])
            row["D1-all"] = _pct(a["all"]["err"], a["all"]["n"])
            row["Density"] = _pct(a["all"]["n_est"], a["all"]["n"])
            row["EPE"] = a["all"]["abs"] / a["all"]["n"] if a["all"]["n"] else float("nan")
            row["n_pixels"] = a["all"]["n"]
            row["n_images"] = self.n_images[grp]
            groups[grp] = row
        notes = []
        if not all(self.has_obj[g] for g in groups):
            notes.append("an image of the group has no obj_map: D1-bg / D1-fg omitted (not invented)")
        return {
            "protocol": self.name,
            "rule": self.rule,
            "n_images": len(self.per_image),
            "groups": groups,
            "units": {"D1-bg": "%", "D1-fg": "%", "D1-all": "%", "Density": "%", "EPE": "px",
                      "n_pixels": "count", "n_images": "count"},
            "notes": notes,
            "per_image": self.per_image,
        }


class Kitti2012Protocol(_Base):
    """KITTI 2012 (stereo devkit): Out-Noc / Out-All at 2, 3, 4, 5 px and Avg-Noc / Avg-All.

    Out = share of GT pixels with |e| > tau (absolute only, no 5 % term); Avg = mean |e| (px); computed per
    image after completion, then averaged over images. Noc = ``disp_noc`` GT (sample ``noc``), All =
    ``disp_occ`` GT (sample ``valid``). Density per image, averaged.
    """

    name = "kitti2012"
    thresholds = (2, 3, 4, 5)
    rule = (
        "KITTI 2012 devkit: estimates completed per row (min of the two neighbours, ends extrapolated); "
        "Out@tau = |e| > tau px (absolute, no 5 % term), Avg = mean |e|; Noc = disp_noc GT (noc), "
        "All = disp_occ GT (valid); each metric computed per image, then averaged over images."
    )

    def __init__(self):
        super().__init__()
        self.rows = {"Noc": [], "All": []}

    def add(self, pred, sample, pred_valid=None) -> dict:
        g = _gt(sample)
        d, pv = _completed(pred, pred_valid, g.shape)
        e = np.abs(d - g)
        masks = {}
        if "noc" in sample:
            masks["Noc"] = _mask(sample, "noc", g.shape)
        if "valid" in sample and not _gt_is_noc(sample):
            masks["All"] = _mask(sample, "valid", g.shape)
        if not masks:
            raise ValueError(f"sample {_sample_name(sample)!r} has neither 'valid' nor 'noc' to evaluate on")
        rec = {"name": _sample_name(sample)}
        for grp, m in masks.items():
            n = int(m.sum())
            if n == 0:
                continue
            em = e[m]
            r = {f"Out-{grp}@{t}px": float((em > t).mean()) for t in self.thresholds}
            r[f"Avg-{grp}"] = float(em.mean())
            r["Density"] = float((m & pv).sum()) / n
            self.rows[grp].append(r)
            rec.update({k if k != "Density" else f"Density-{grp}": v for k, v in r.items()})
        self.per_image.append(rec)
        return rec

    def result(self) -> dict:
        groups = {}
        for grp, rows in self.rows.items():
            if not rows:
                continue
            row = {}
            for k in rows[0]:
                vals = [r[k] for r in rows]
                mean = float(np.mean(vals))
                row[k] = mean if k.startswith("Avg") else 100.0 * mean
            row["n_images"] = len(rows)
            groups[grp] = row
        units = {f"Out-{g}@{t}px": "%" for g in ("Noc", "All") for t in self.thresholds}
        units.update({"Avg-Noc": "px", "Avg-All": "px", "Density": "%", "n_images": "count"})
        return {
            "protocol": self.name,
            "rule": self.rule,
            "n_images": len(self.per_image),
            "groups": groups,
            "units": units,
            "notes": [],
            "per_image": self.per_image,
        }


class DenseProtocol(_Base):
    """Dense-GT datasets (SceneFlow, Spring, synthetic): EPE, 1/2/3-px error, D1, and occlusion flanks.

    Pixels: "All" = GT-valid pixels (``valid``), restricted to ``d_gt < max_disp`` when ``max_disp`` is set
    (the SceneFlow convention; say which); "Noc" / "Occ" (= All minus Noc) where the sample has ``noc``.
    Aggregation: pixel-weighted over the whole dataset. ``n-px`` = share with |e| > n px; D1 = KITTI rule.
    The flank group pools the left/right occlusion-flank bands of every image (see metrics/flanks.py).
    """

    thresholds = (1, 2, 3)

    def __init__(self, name: str = "dense", max_disp: float | None = None, resolution_note: str = "",
                 flanks: bool = True):
        super().__init__()
        if max_disp is not None and not (max_disp > 0):
            raise ValueError(f"max_disp must be positive or None, got {max_disp!r}")
        self.name = name
        self.max_disp = max_disp
        self.flanks = flanks
        self.acc = {}
        self.flank_acc = None
        lim = f" and d_gt < {max_disp:g} px" if max_disp is not None else ""
        self.rule = (
            f"{name}: All = GT-valid pixels{lim}; Noc / Occ (All minus Noc) where a noc map exists; "
            "EPE = mean |e| (px), n-px = |e| > n px, D1 = |e| > 3 px and > 5 % of d_gt; counts summed over "
            "images and divided once (pixel-weighted); missing estimates completed by the KITTI rule. "
            "Flanks: occlusion-flank bands of the dense GT (docs/metrics.md), pooled." + resolution_note
        )

    def _acc(self, grp, e, g):
        a = self.acc.setdefault(grp, {"n": 0, "abs": 0.0, "d1": 0, **{t: 0 for t in self.thresholds}})
        a["n"] += int(e.size)
        a["abs"] += float(e.sum())
        a["d1"] += int(d1_outliers(e, g).sum())
        for t in self.thresholds:
            a[t] += int((e > t).sum())

    def add(self, pred, sample, pred_valid=None) -> dict:
        g = _gt(sample)
        valid = _mask(sample, "valid", g.shape) if "valid" in sample else np.isfinite(g)
        d, pv = _completed(pred, pred_valid, g.shape)
        g0 = np.where(valid, g, 0.0)
        e = np.abs(d - g0)
        m_all = valid.copy()
        if self.max_disp is not None:
            m_all &= g0 < self.max_disp
        masks = {"All": m_all}
        if "noc" in sample:
            noc = _mask(sample, "noc", g.shape)
            masks["Noc"] = m_all & noc
            masks["Occ"] = m_all & ~noc
        rec = {"name": _sample_name(sample)}
        for grp, m in masks.items():
            self._acc(grp, e[m], g0[m])
            if grp == "All":
                n = int(m.sum())
                rec["EPE"] = float(e[m].mean()) if n else float("nan")
                rec["3px"] = float((e[m] > 3).mean()) if n else float("nan")
                rec["n"] = n
                rec["Density"] = float((m & pv).sum()) / n if n else float("nan")
        if self.flanks:
            s = flank_sums(d, g0, valid)
            if self.flank_acc is None:
                self.flank_acc = dict.fromkeys(s, 0)
            for k, v in s.items():
                self.flank_acc[k] += v
            rec["flanks"] = flank_summary(s)
        self.per_image.append(rec)
        return rec

    def result(self) -> dict:
        groups = {}
        for grp in ("All", "Noc", "Occ"):
            if grp not in self.acc:
                continue
            a = self.acc[grp]
            n = a["n"]
            row = {"EPE": a["abs"] / n if n else float("nan")}
            for t in self.thresholds:
                row[f"{t}px"] = _pct(a[t], n)
            row["D1"] = _pct(a["d1"], n)
            row["n_pixels"] = n
            groups[grp] = row
        if self.flanks and self.flank_acc is not None:
            f = flank_summary(self.flank_acc)
            groups["Flanks"] = {
                "EPE-left": f["epe_left"], "EPE-right": f["epe_right"], "EPE-ratio": f["ratio_epe"],
                "D1-left": 100.0 * f["d1_left"], "D1-right": 100.0 * f["d1_right"], "D1-ratio": f["ratio_d1"],
                "n-left": f["n_left"], "n-right": f["n_right"],
            }
        units = {"EPE": "px", "1px": "%", "2px": "%", "3px": "%", "D1": "%", "n_pixels": "count",
                 "EPE-left": "px", "EPE-right": "px", "EPE-ratio": "ratio", "D1-left": "%", "D1-right": "%",
                 "D1-ratio": "ratio", "n-left": "count", "n-right": "count"}
        return {"protocol": self.name, "rule": self.rule, "n_images": len(self.per_image), "groups": groups,
                "units": units, "notes": [], "per_image": self.per_image}


class MiddleburyProtocol(_Base):
    """Middlebury: bad-0.5 / bad-1.0 / bad-2.0 / bad-4.0 (|e| > t px, absolute) and avgerr (mean |e|, px).

    Pixels: "nonocc" = the dataset's non-occluded mask (sample ``noc``), "all" = every GT pixel (``valid``),
    "disc" = the v2 set's near-discontinuity mask (sample ``disc``, where the loader gives it). Aggregation: per image (as the Middlebury tables), then the plain mean over images. Disparities at the
    resolution of the GT given (v2: quarter size).
    """

    name = "middlebury"
    thresholds = (0.5, 1.0, 2.0, 4.0)
    rule = (
        "Middlebury: bad-t = |e| > t px (absolute), avgerr = mean |e| px; nonocc = noc mask, all = GT-valid "
        "pixels, disc = near-discontinuity mask (v2); per image, then averaged over images; missing estimates completed by the KITTI rule."
    )

    def __init__(self):
        super().__init__()
        self.rows = {"nonocc": [], "all": [], "disc": []}

    def add(self, pred, sample, pred_valid=None) -> dict:
        g = _gt(sample)
        valid = _mask(sample, "valid", g.shape) if "valid" in sample else np.isfinite(g)
        d, _pv = _completed(pred, pred_valid, g.shape)
        e = np.abs(d - np.where(valid, g, 0.0))
        masks = {"all": valid}
        if "noc" in sample:
            masks["nonocc"] = _mask(sample, "noc", g.shape) & valid
        if "disc" in sample:
            masks["disc"] = _mask(sample, "disc", g.shape) & valid
        rec = {"name": _sample_name(sample)}
        for grp, m in masks.items():
            if not m.any():
                continue
            em = e[m]
            r = {f"bad-{t:.1f}": float((em > t).mean()) for t in self.thresholds}
            r["avgerr"] = float(em.mean())
            self.rows[grp].append(r)
            rec.update({f"{grp}/{k}": v for k, v in r.items()})
        self.per_image.append(rec)
        return rec

    def result(self) -> dict:
        groups = {}
        for grp in ("nonocc", "all", "disc"):
            rows = self.rows[grp]
            if not rows:
                continue
            row = {k: float(np.mean([r[k] for r in rows])) * (1 if k == "avgerr" else 100.0) for k in rows[0]}
            row["n_images"] = len(rows)
            groups[grp] = row
        units = {f"bad-{t:.1f}": "%" for t in self.thresholds}
        units.update({"avgerr": "px", "n_images": "count"})
        return {"protocol": self.name, "rule": self.rule, "n_images": len(self.per_image), "groups": groups,
                "units": units, "notes": [], "per_image": self.per_image}


PROTOCOLS = ("kitti2015", "kitti2012", "sceneflow", "spring", "middlebury", "synthetic", "dense")


def build_protocol(dataset: str, max_disp: float | None = None):
    """The protocol for a dataset name. ``max_disp`` applies to SceneFlow (default 192 px there)."""
    if dataset == "kitti2015":
        return Kitti2015Protocol()
    if dataset == "kitti2012":
        return Kitti2012Protocol()
    if dataset == "middlebury":
        return MiddleburyProtocol()
    if dataset == "sceneflow":
        return DenseProtocol("sceneflow", max_disp=192.0 if max_disp is None else max_disp)
    if dataset == "spring":
        return DenseProtocol("spring", max_disp=max_disp,
                             resolution_note=" Spring's official scoring rules were not available: "
                             "numbers are at the resolution of the loaded GT.")
    if dataset in ("synthetic", "dense", "folder"):
        return DenseProtocol(dataset, max_disp=max_disp)
    raise ValueError(f"dataset must be one of {', '.join(PROTOCOLS)}, got {dataset!r}")
