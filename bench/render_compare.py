"""Our renderer beside MuJoCo's (OSMesa) on the same dm_control states, for every task (CPU).

    MUJOCO_GL=osmesa python bench/render_compare.py --states 20 --grid docs/render_grid.png

Prints per task: mean foreground IoU of the geom segmentation, mean absolute RGB difference (0-255,
over all pixels and channels) and geoms MuJoCo shows with >= 20 pixels that we miss; writes a
picture grid (per task: ours | MuJoCo for the first state, upscaled 2x) when --grid is given.
"""

from __future__ import annotations

import argparse
import os
import pathlib
import sys

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))
os.environ.setdefault("MUJOCO_GL", "osmesa")

import cv2  # noqa: E402
import numpy as np  # noqa: E402

import tasks  # noqa: E402
from bench.common import print_table, save  # noqa: E402
from tasks.render_check import compare  # noqa: E402


def label(img: np.ndarray, text: str) -> np.ndarray:
    out = np.concatenate([np.full((14, img.shape[1], 3), 255, np.uint8), img], 0)
    cv2.putText(out, text, (2, 11), cv2.FONT_HERSHEY_SIMPLEX, 0.33, (0, 0, 0), 1, cv2.LINE_AA)
    return out


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--tasks", nargs="*", default=None)
    p.add_argument("--states", type=int, default=20)
    p.add_argument("--grid", default=None, help="write the picture grid here (PNG)")
    a = p.parse_args()
    rows, tiles = [], []
    for name in a.tasks or tasks.DMC_TASKS:
        res = compare(name, n=a.states)
        rgb = float(np.abs(res["ours_rgb"].astype(int) - res["ref_rgb"].astype(int)).mean())
        rows.append(
            [name, f"{res['iou'].mean():.3f}", f"{res['iou'].min():.3f}", f"{rgb:.1f}", str(res["missing"] or "-")]
        )
        print(rows[-1], flush=True)
        pair = np.concatenate([res["ours_rgb"][0], np.full((64, 2, 3), 255, np.uint8), res["ref_rgb"][0]], 1)
        tiles.append(label(np.repeat(np.repeat(pair, 2, 0), 2, 1), name))
    header = ["task", "mean fg IoU", "min fg IoU", "mean |RGB diff| (0-255)", "missed geoms (>= 20 px)"]
    text = print_table(f"Renderer vs MuJoCo on {a.states} dm_control states per task (64x64)", header, rows)
    save("render_compare", text, rows, header)
    if a.grid:
        cols = 4
        while len(tiles) % cols:
            tiles.append(np.full_like(tiles[0], 255))
        grid = np.concatenate([np.concatenate(tiles[i : i + cols], 1) for i in range(0, len(tiles), cols)], 0)
        cv2.imwrite(a.grid, cv2.cvtColor(grid, cv2.COLOR_RGB2BGR))
        print(f"wrote {a.grid} (each tile: ours | MuJoCo)")


if __name__ == "__main__":
    main()
