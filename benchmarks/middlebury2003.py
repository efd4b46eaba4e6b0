"""`python -m benchmarks.middlebury2003 SRC OUT`: Middlebury 2003 scenes (Cones, Teddy: quarter size, 450 x 375)
as the MiddEval3 layout `eval.py --data OUT` reads, so the demo models can be scored on real RGB pairs.

SRC holds one folder per scene with the 2003 files: `im2.png` (left), `im6.png` (right), `disp2.png` and
`disp6.png` (ground truth in quarter pixels, 0 unknown: Scharstein and Szeliski, CVPR 2003).  Each scene becomes
`OUT/<scene>/` with `im0.png`, `im1.png`, `disp0GT.pfm` (pixels, inf where unknown), `mask0nocc.png` (255 where
the left ground truth agrees with the right one within 1 px at its match, 128 elsewhere, 0 unknown: the 2003
set's own occlusion masks are not among its files) and a `calib.txt` (the 2003 set gives no calibration:
focal length and baseline are placeholders, doffs 0, so only the disparity metrics mean anything).  OUT must
not exist (nothing is overwritten); its name should contain "middlebury" so that the layout is read as
Middlebury's (`rgbnir_jax.data.benchmarks.middlebury_or_eth3d`).
"""

from __future__ import annotations

import argparse
import pathlib
import shutil

import cv2
import numpy as np

GT_SCALE = 4.0  # quarter-size ground truth is stored in quarter pixels
CONSISTENT_PX = 1.0


def nonoccluded(left: np.ndarray, right: np.ndarray) -> np.ndarray:
    """(H, W) bool: left-view pixels whose disparity d (px) the right view's ground truth at x - d repeats
    within `CONSISTENT_PX`; `left`, `right` (H, W) float32 px, NaN unknown."""
    h, w = left.shape
    x = np.arange(w)[None, :] - np.nan_to_num(left, nan=0.0)
    xr = np.clip(np.rint(x).astype(int), 0, w - 1)
    back = right[np.arange(h)[:, None], xr]
    return (x >= 0) & (np.abs(back - left) <= CONSISTENT_PX)


def convert_scene(src: pathlib.Path, dst: pathlib.Path) -> None:
    """One 2003 scene folder -> one MiddEval3 scene folder (module doc)."""
    disps = []
    for name in ("disp2.png", "disp6.png"):
        raw = cv2.imread(str(src / name), cv2.IMREAD_GRAYSCALE)
        if raw is None:
            raise SystemExit(f"{src / name}: missing or unreadable")
        disps.append(np.where(raw > 0, raw / GT_SCALE, np.nan).astype(np.float32))
    left, right = disps
    dst.mkdir(parents=True)
    shutil.copyfile(src / "im2.png", dst / "im0.png")
    shutil.copyfile(src / "im6.png", dst / "im1.png")
    known = np.isfinite(left)
    mask = np.where(known, np.where(nonoccluded(left, right), 255, 128), 0).astype(np.uint8)
    cv2.imwrite(str(dst / "mask0nocc.png"), mask)
    h, w = left.shape
    with open(dst / "disp0GT.pfm", "wb") as f:  # PFM: bottom row first, little-endian (negative scale)
        f.write(f"Pf\n{w} {h}\n-1.0\n".encode())
        f.write(np.flipud(np.where(known, left, np.inf)).astype("<f4").tobytes())
    f_px = float(w)
    (dst / "calib.txt").write_text(
        f"cam0=[{f_px} 0 {w / 2}; 0 {f_px} {h / 2}; 0 0 1]\ncam1=[{f_px} 0 {w / 2}; 0 {f_px} {h / 2}; 0 0 1]\n"
        f"doffs=0\nbaseline=100\nwidth={w}\nheight={h}\nndisp={int(np.nanmax(left)) + 1}\n")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m benchmarks.middlebury2003", description=__doc__.split("\n\n")[0])
    p.add_argument("src", type=pathlib.Path, help="folder of 2003 scene folders (im2.png, im6.png, disp2.png, disp6.png)")
    p.add_argument("out", type=pathlib.Path, help="new folder for the MiddEval3 layout")
    args = p.parse_args(argv)
    if args.out.exists():
        raise SystemExit(f"{args.out}: exists; give a new folder")
    scenes = sorted(d for d in args.src.iterdir() if (d / "im2.png").is_file())
    if not scenes:
        raise SystemExit(f"{args.src}: no scene folder with im2.png")
    for scene in scenes:
        convert_scene(scene, args.out / scene.name)
        print(f"{scene.name}: {args.out / scene.name}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
