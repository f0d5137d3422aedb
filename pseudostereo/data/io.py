"""Readers and writers for the disparity and image files of the stereo benchmarks.

All disparities are in pixels at the resolution of the file, aligned with the view the file belongs to
(left-view files: the left pixel at column ``x`` matches the right pixel at ``x - d``).

* KITTI 2012 / 2015 disparity PNG: uint16, ``d = value / 256``, ``0`` = no ground truth
  (:func:`read_kitti_disparity`, :func:`write_kitti_disparity`, devkit encoding).
* PFM (SceneFlow, Middlebury 2014): float32 raster stored bottom row first, header ``Pf`` (1 channel) or
  ``PF`` (3 channels), ``W H``, scale whose sign gives the byte order (negative = little-endian)
  (:func:`read_pfm`, :func:`write_pfm`).
* Spring ``.dsp5``: HDF5 file with dataset ``disparity``, NaN = no ground truth; needs the optional
  dependency h5py (:func:`read_dsp5`, :func:`write_dsp5`).
* Images: :func:`read_image` returns float32 ``[3, H, W]`` RGB in ``[0, 1]`` (8- or 16-bit, grey, palette
  or RGBA files); :func:`read_grey` reads masks and palette PNGs as grey levels (never raw palette indices).

Every reader raises ``FileNotFoundError`` naming the path for a missing file and ``ValueError`` naming the
path for a file that cannot be decoded.
"""
from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np

__all__ = [
    "read_kitti_disparity",
    "write_kitti_disparity",
    "read_pfm",
    "write_pfm",
    "read_dsp5",
    "write_dsp5",
    "read_image",
    "decode_image",
    "image_to_float",
    "read_grey",
    "write_image",
    "read_disparity",
]

PathLike = str | os.PathLike

# OpenCV's worker-thread pool does not survive fork(): a DataLoader worker forked after the parent process
# ran a parallel OpenCV function deadlocks as soon as it calls cv2.setNumThreads (pthread_cond_destroy on the
# pool's inherited condition variable; observed here with the default fork start method). The data code
# therefore runs OpenCV single-threaded in every process from the moment it is imported; DataLoader workers
# provide the parallelism. (Calling setNumThreads in the parent, before any fork, is safe.)
cv2.setNumThreads(1)

_H5PY_MESSAGE = (
    "reading or writing Spring .dsp5 files needs h5py, an optional dependency: "
    "`pip install h5py` (or `pip install pseudostereo[spring]`)"
)


def _existing(path: PathLike) -> Path:
    p = Path(path)
    if not p.is_file():
        if p.exists():
            raise ValueError(f"{p}: not a regular file")
        raise FileNotFoundError(f"{p}: no such file")
    return p


def _imread(path: PathLike, flags: int) -> np.ndarray:
    p = _existing(path)
    # cv2.imread does not accept every path on every platform and returns None on failure: decode bytes.
    data = np.fromfile(str(p), dtype=np.uint8)
    img = cv2.imdecode(data, flags) if data.size else None
    if img is None:
        raise ValueError(f"{p}: cannot decode as an image (corrupt, truncated or not an image file)")
    return img


# ----------------------------------------------------------------------------------------------------------
# KITTI disparity PNG
# ----------------------------------------------------------------------------------------------------------
def read_kitti_disparity(path: PathLike) -> tuple[np.ndarray, np.ndarray]:
    """Read a KITTI 2012/2015 disparity PNG (``disp_occ*``, ``disp_noc*``, ``disp_0`` submissions).

    Returns:
        ``(disp, valid)``: ``disp`` float32 [H, W] in pixels (``value / 256``, 0 where invalid) and
        ``valid`` bool [H, W] (stored value > 0).

    Raises:
        FileNotFoundError: the file does not exist.
        ValueError: the file is not a single-channel 16-bit PNG (e.g. an 8-bit file, which would silently
            lose the sub-pixel part).
    """
    raw = _imread(path, cv2.IMREAD_UNCHANGED)
    if raw.dtype != np.uint16 or raw.ndim != 2:
        raise ValueError(
            f"{path}: a KITTI disparity PNG must be single-channel uint16, got {raw.dtype} with shape "
            f"{raw.shape}"
        )
    valid = raw > 0
    disp = raw.astype(np.float32) / 256.0
    return disp, valid


def write_kitti_disparity(path: PathLike, disp, valid=None) -> None:
    """Write a disparity map as a KITTI uint16 PNG (devkit encoding).

    ``value = min(round(d * 256), 65535)`` for valid pixels, an exact (or rounded-to) zero disparity is stored
    as 1 so that it stays valid, invalid pixels are stored as 0.

    Args:
        path: output file (``.png``); parent folders are created.
        disp: [H, W] (or [1, H, W]) disparity in pixels, numpy or torch.
        valid: optional bool mask of the same shape. Default: pixels with a finite disparity ``>= 0``
            (the devkit's convention: negative = invalid). A disparity read with
            :func:`read_kitti_disparity` is 0 where invalid, so pass its ``valid`` back for a round trip.

    Raises:
        ValueError: wrong shape, or a pixel marked valid whose disparity is negative or not finite.
    """
    d = _as_2d_float(disp, "disp")
    if valid is None:
        with np.errstate(invalid="ignore"):
            v = np.isfinite(d) & (d >= 0)
    else:
        v = _as_2d(valid, "valid").astype(bool)
        if v.shape != d.shape:
            raise ValueError(f"valid must have the shape of disp {d.shape}, got {v.shape}")
        bad = v & ~(np.isfinite(d) & (d >= 0))
        if bad.any():
            raise ValueError(
                f"disp has {int(bad.sum())} pixels marked valid that are negative or not finite; "
                "KITTI PNGs store disparities >= 0 only"
            )
    value = np.zeros(d.shape, dtype=np.float64)
    value[v] = np.minimum(np.round(d[v].astype(np.float64) * 256.0), 65535.0)
    value[v] = np.maximum(value[v], 1.0)
    out = value.astype(np.uint16)
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(p), out):
        raise ValueError(f"{p}: cannot write a PNG here (check the extension and permissions)")


# ----------------------------------------------------------------------------------------------------------
# PFM
# ----------------------------------------------------------------------------------------------------------
def _read_token(f) -> bytes:
    """Next whitespace-delimited token of a PFM header (handles `W H` on one or two lines)."""
    token = b""
    while True:
        c = f.read(1)
        if not c:
            return token
        if c.isspace():
            if token:
                return token
            continue
        token += c


def read_pfm(path: PathLike) -> np.ndarray:
    """Read a PFM file (SceneFlow disparity, Middlebury 2014 ``disp0GT.pfm``).

    Returns:
        float32 [H, W] for ``Pf`` files or [H, W, 3] for ``PF`` files, top row first (the file stores the
        bottom row first; this reader flips it). Values are as stored (Middlebury's ``inf`` = unknown).

    Raises:
        FileNotFoundError, ValueError (bad header or truncated raster), each naming the path.
    """
    p = _existing(path)
    with open(p, "rb") as f:
        magic = _read_token(f)
        if magic not in (b"PF", b"Pf"):
            raise ValueError(f"{p}: not a PFM file (header must start with 'PF' or 'Pf', got {magic[:8]!r})")
        channels = 3 if magic == b"PF" else 1
        try:
            w = int(_read_token(f))
            h = int(_read_token(f))
            scale = float(_read_token(f))
        except ValueError:
            raise ValueError(f"{p}: malformed PFM header (expected 'W H' then a scale)") from None
        if w <= 0 or h <= 0 or scale == 0:
            raise ValueError(f"{p}: malformed PFM header (W={w}, H={h}, scale={scale})")
        # the single whitespace byte after the scale was consumed by _read_token
        endian = "<" if scale < 0 else ">"
        count = w * h * channels
        raw = f.read(4 * count)
    if len(raw) != 4 * count:
        raise ValueError(f"{p}: truncated PFM raster ({len(raw)} bytes, expected {4 * count} for {w}x{h}x{channels})")
    data = np.frombuffer(raw, dtype=endian + "f4").astype(np.float32)
    shape = (h, w, 3) if channels == 3 else (h, w)
    return np.ascontiguousarray(np.flipud(data.reshape(shape)))


def write_pfm(path: PathLike, data, scale: float = 1.0) -> None:
    """Write float32 data as PFM (little-endian, i.e. negative scale in the header, bottom row first).

    Args:
        data: [H, W], [H, W, 1] or [H, W, 3] array (numpy or torch), top row first.
        scale: magnitude written in the header (the sign is set by the byte order).
    """
    a = _to_numpy(data).astype(np.float32)
    if a.ndim == 3 and a.shape[2] == 1:
        a = a[:, :, 0]
    if not (a.ndim == 2 or (a.ndim == 3 and a.shape[2] == 3)):
        raise ValueError(f"data must have shape [H, W], [H, W, 1] or [H, W, 3], got {a.shape}")
    if scale == 0 or not np.isfinite(scale):
        raise ValueError(f"scale must be finite and non-zero, got {scale}")
    h, w = a.shape[:2]
    header = f"{'PF' if a.ndim == 3 else 'Pf'}\n{w} {h}\n{-abs(scale):g}\n".encode("ascii")
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    with open(p, "wb") as f:
        f.write(header)
        f.write(np.ascontiguousarray(np.flipud(a)).astype("<f4").tobytes())


# ----------------------------------------------------------------------------------------------------------
# Spring .dsp5
# ----------------------------------------------------------------------------------------------------------
def _h5py():
    try:
        import h5py
    except ImportError as exc:
        raise ImportError(_H5PY_MESSAGE) from exc
    return h5py


def read_dsp5(path: PathLike) -> np.ndarray:
    """Read a Spring ``.dsp5`` disparity file (HDF5, dataset ``disparity``).

    Returns:
        float32 [H, W] in pixels at the file's resolution (Spring stores twice the image resolution per
        axis; loaders take ``[::2, ::2]``), NaN where there is no ground truth.

    Raises:
        ImportError: h5py is not installed (the message says ``pip install h5py``).
        FileNotFoundError, ValueError: missing file, not HDF5, or no ``disparity`` dataset, naming the path.
    """
    p = _existing(path)
    h5py = _h5py()
    try:
        with h5py.File(p, "r") as f:
            if "disparity" not in f:
                raise ValueError(f"{p}: .dsp5 file has no 'disparity' dataset (keys: {list(f.keys())})")
            d = np.asarray(f["disparity"], dtype=np.float32)
    except OSError as exc:
        raise ValueError(f"{p}: cannot read as HDF5 (.dsp5): {exc}") from None
    if d.ndim != 2:
        raise ValueError(f"{p}: 'disparity' must be 2-D, got shape {d.shape}")
    return d


def write_dsp5(path: PathLike, disp) -> None:
    """Write a float32 [H, W] disparity (NaN = no ground truth) as a Spring ``.dsp5`` file (gzip HDF5)."""
    d = _as_2d_float(disp, "disp")
    h5py = _h5py()
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    with h5py.File(p, "w") as f:
        f.create_dataset("disparity", data=d, compression="gzip", compression_opts=4)


# ----------------------------------------------------------------------------------------------------------
# Images and masks
# ----------------------------------------------------------------------------------------------------------
def read_image(path: PathLike) -> np.ndarray:
    """Read an image as float32 [3, H, W] RGB in [0, 1].

    8-bit files are divided by 255, 16-bit files by 65535; grey images are replicated to three channels,
    an alpha channel is dropped, palette PNGs are expanded to their colours.
    """
    return image_to_float(decode_image(path))


def decode_image(path: PathLike) -> np.ndarray:
    """Decode an image file to its stored integers: [H, W, 3] RGB, uint8 or uint16 (float32 for float files).

    Grey images are replicated to three channels and alpha is dropped, as in :func:`read_image`; this is the
    compact form a loader may cache (:func:`image_to_float` converts it).
    """
    img = _imread(path, cv2.IMREAD_UNCHANGED)
    if img.ndim == 3 and img.shape[2] == 1:
        img = img[:, :, 0]
    if img.dtype not in (np.uint8, np.uint16, np.float32):
        raise ValueError(f"{path}: unsupported image dtype {img.dtype}")
    if img.ndim == 2:
        # palette PNGs come back as 3-channel from IMREAD_UNCHANGED; a 2-D result is true greyscale
        return np.repeat(img[:, :, None], 3, axis=2)
    if img.shape[2] == 3:
        return np.ascontiguousarray(img[:, :, ::-1])
    if img.shape[2] == 4:
        return np.ascontiguousarray(img[:, :, 2::-1])
    raise ValueError(f"{path}: unsupported number of channels {img.shape[2]}")


def image_to_float(img: np.ndarray) -> np.ndarray:
    """[H, W, 3] uint8 / uint16 / float32 RGB -> float32 [3, H, W] in [0, 1] (a new array)."""
    scale = {np.dtype(np.uint8): 255.0, np.dtype(np.uint16): 65535.0, np.dtype(np.float32): 1.0}.get(img.dtype)
    if scale is None or img.ndim != 3 or img.shape[2] != 3:
        raise ValueError(f"image must be [H, W, 3] uint8, uint16 or float32, got {img.dtype} {img.shape}")
    out = np.ascontiguousarray(img.transpose(2, 0, 1), dtype=np.float32)
    if scale != 1.0:
        out *= np.float32(1.0 / scale)
    return out


def read_grey(path: PathLike) -> np.ndarray:
    """Read a mask or 8-bit ground-truth image as its grey levels, uint8 [H, W].

    Palette PNGs are converted through their colour table (not raw palette indices), as Middlebury v2's
    ``groundtruth.png`` and masks need.
    """
    img = _imread(path, cv2.IMREAD_GRAYSCALE)
    return img


def write_image(path: PathLike, image) -> None:
    """Write a float [3, H, W] RGB image in [0, 1] (numpy or torch) as an 8-bit file (PNG by extension)."""
    a = _to_numpy(image).astype(np.float32)
    if a.ndim != 3 or a.shape[0] != 3:
        raise ValueError(f"image must have shape [3, H, W], got {a.shape}")
    u8 = np.clip(np.round(a * 255.0), 0, 255).astype(np.uint8).transpose(1, 2, 0)[:, :, ::-1]
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(p), np.ascontiguousarray(u8)):
        raise ValueError(f"{p}: cannot write an image here (check the extension and permissions)")


def read_disparity(path: PathLike) -> tuple[np.ndarray, np.ndarray]:
    """Read any supported disparity file by extension: ``.png`` (KITTI), ``.pfm``, ``.dsp5``.

    Returns:
        ``(disp float32 [H, W], valid bool [H, W])``; invalid pixels (0 in PNG, non-finite in PFM/dsp5)
        have ``disp = 0``. A 3-channel PFM uses its first channel.
    """
    suffix = Path(path).suffix.lower()
    if suffix == ".png":
        return read_kitti_disparity(path)
    if suffix == ".pfm":
        d = read_pfm(path)
        if d.ndim == 3:
            d = d[:, :, 0]
    elif suffix == ".dsp5":
        d = read_dsp5(path)
    else:
        raise ValueError(f"{path}: unknown disparity format {suffix!r} (expected .png, .pfm or .dsp5)")
    valid = np.isfinite(d)
    return np.where(valid, d, 0).astype(np.float32), valid


# ----------------------------------------------------------------------------------------------------------
def _to_numpy(a) -> np.ndarray:
    if hasattr(a, "detach"):
        a = a.detach().cpu().numpy()
    return np.asarray(a)


def _as_2d(a, name: str) -> np.ndarray:
    a = _to_numpy(a)
    if a.ndim == 3 and a.shape[0] == 1:
        a = a[0]
    if a.ndim != 2:
        raise ValueError(f"{name} must have shape [H, W] or [1, H, W], got {a.shape}")
    return a


def _as_2d_float(a, name: str) -> np.ndarray:
    a = _as_2d(a, name)
    if not np.issubdtype(a.dtype, np.floating) and not np.issubdtype(a.dtype, np.integer):
        raise ValueError(f"{name} must be numeric, got {a.dtype}")
    return a.astype(np.float32)
