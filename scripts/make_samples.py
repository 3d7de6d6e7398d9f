#!/usr/bin/env python3
"""Sample IR frames for the beadtrack demo, written to data/samples/.

Run from the repository root (same venv as scripts/golden/opencv_golden.py):

    target/cv-venv/bin/python scripts/make_samples.py

Frames come from make_frame() of the shared bench's gen_images.py (located as
../shared/bench relative to the repository root, or via BEADTRACK_SHARED = the
shared/ folder or its bench/ subfolder), 320x256, frame_params(0..5):

  weld_320x256_<i>_u16.png   i = 0..5   16-bit PNG, raw counts
  weld_320x256_<i>_u8.png    i = 0, 1   8-bit PNG, gen_images.stretch_u8 (1 %/99 %)
  weld_320x256_0_u16.tif                16-bit TIFF of frame 0 (cv2.imwrite)
  weld_320x256_0_u8.tif                 8-bit TIFF of frame 0 (stretch_u8)
"""
import os
import sys

import cv2
import numpy as np

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
OUT = os.path.join(REPO, "data", "samples")
W, H = 320, 256


def find_bench_dir():
    cands = []
    env = os.environ.get("BEADTRACK_SHARED")
    if env:
        cands += [os.path.join(env, "bench"), env]
    cands.append(os.path.join(os.path.dirname(REPO), "shared", "bench"))
    for c in cands:
        if os.path.isfile(os.path.join(c, "gen_images.py")):
            return os.path.abspath(c)
    sys.exit("gen_images.py not found; tried: " + ", ".join(cands))


sys.path.insert(0, find_bench_dir())
from gen_images import make_frame, frame_params, stretch_u8  # noqa: E402


def write(name, img, params=()):
    path = os.path.join(OUT, name)
    assert cv2.imwrite(path, img, list(params)), path
    back = cv2.imread(path, cv2.IMREAD_UNCHANGED)
    assert back is not None and back.dtype == img.dtype and np.array_equal(back, img), path
    print(f"{os.path.relpath(path, REPO)}  {img.dtype} {img.shape[1]}x{img.shape[0]}  "
          f"min {img.min()} max {img.max()}  {os.path.getsize(path)} bytes")


def main():
    os.makedirs(OUT, exist_ok=True)
    png = (cv2.IMWRITE_PNG_COMPRESSION, 9)
    for i in range(6):
        img = make_frame(W, H, **frame_params(i))
        write(f"weld_{W}x{H}_{i}_u16.png", img, png)
        if i < 2:
            write(f"weld_{W}x{H}_{i}_u8.png", stretch_u8(img), png)
        if i == 0:
            write(f"weld_{W}x{H}_{i}_u16.tif", img)
            write(f"weld_{W}x{H}_{i}_u8.tif", stretch_u8(img))


if __name__ == "__main__":
    main()
