"""Figure of docs/render.md: a real KITTI 2015 frame rendered with its own ground truth.

    python docs/scripts/render_figure.py [--data ../shared/data] [--out docs/images/render_kitti.png]

Panels (top to bottom): the left image (source); the real right image; the pseudo right view
render(left, GT, +1, fill_iters=4), the sparse GT completed by the KITTI devkit's interpolation rule;
the holes of the pseudo view (red, target-aligned); the valid mask on the left image (green = landed and won,
red = occluded or dropped, source-aligned).
"""
import argparse
from pathlib import Path

import cv2
import numpy as np
import torch

import pseudostereo
from pseudostereo.data.io import read_image, read_kitti_disparity
from pseudostereo.metrics.completion import kitti_complete


def to_u8(img):
    return (np.clip(img.transpose(1, 2, 0), 0, 1) * 255).astype(np.uint8)


def label(tile, text):
    tile = tile.copy()
    cv2.putText(tile, text, (8, 26), cv2.FONT_HERSHEY_SIMPLEX, 0.8, (0, 0, 0), 4, cv2.LINE_AA)
    cv2.putText(tile, text, (8, 26), cv2.FONT_HERSHEY_SIMPLEX, 0.8, (255, 255, 255), 1, cv2.LINE_AA)
    return tile


def main():
    here = Path(__file__).resolve()
    p = argparse.ArgumentParser()
    p.add_argument("--data", type=Path, default=here.parents[3] / "shared" / "data")
    p.add_argument("--frame", default="000000_10")
    p.add_argument("--out", type=Path, default=here.parents[1] / "images" / "render_kitti.png")
    a = p.parse_args()
    root = a.data / "kitti2015" / "training"
    left = read_image(root / "image_2" / f"{a.frame}.png")
    right = read_image(root / "image_3" / f"{a.frame}.png")
    gt, valid = read_kitti_disparity(root / "disp_occ_0" / f"{a.frame}.png")
    # LiDAR GT is sparse: complete it by the KITTI devkit's rule (row-wise background interpolation) so the
    # render shows a whole view; pixels the rule leaves unfilled (-1) are NaN and dropped.
    dense = kitti_complete(gt, valid)
    disp = np.where(dense >= 0, dense, np.nan).astype(np.float32)
    out = pseudostereo.render(torch.from_numpy(left)[None], torch.from_numpy(disp)[None, None], 1.0, 4)
    pseudo = out.image[0].numpy()
    hole = out.hole[0, 0].numpy()
    ok = out.valid[0, 0].numpy()
    holes = to_u8(pseudo)
    holes[hole] = (0.4 * holes[hole] + 0.6 * np.array([255, 0, 0])).astype(np.uint8)
    vis = to_u8(left)
    lidar = dense >= 0
    vis[lidar & ok] = (0.5 * vis[lidar & ok] + 0.5 * np.array([0, 255, 0])).astype(np.uint8)
    vis[lidar & ~ok] = (0.3 * vis[lidar & ~ok] + 0.7 * np.array([255, 0, 0])).astype(np.uint8)
    tiles = [
        label(to_u8(left), "left image (source)"),
        label(to_u8(right), "real right image"),
        label(to_u8(pseudo), "pseudo right view: render(left, completed GT, +1, fill_iters=4)"),
        label(holes, f"holes before filling (red): {hole.mean() * 100:.1f} % of pixels"),
        label(vis, f"valid on the left view: green kept, red occluded ({(lidar & ~ok).sum() / lidar.sum() * 100:.1f} % of GT px)"),
    ]
    a.out.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(a.out), cv2.cvtColor(np.concatenate(tiles, 0), cv2.COLOR_RGB2BGR))
    print(f"wrote {a.out}: holes {hole.mean():.3f}, occluded GT px {(lidar & ~ok).sum() / lidar.sum():.3f}")


if __name__ == "__main__":
    main()
