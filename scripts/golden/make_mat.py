#!/usr/bin/env python3
"""MATLAB v5 golden files for the .mat reader (crates/beadtrack-io/tests/mat.rs).

Written by scipy.io.savemat, as a lab's Python or MATLAB would. Run from the
repository root:

    python3 -m venv target/cv-venv && target/cv-venv/bin/pip install numpy scipy
    target/cv-venv/bin/python scripts/golden/make_mat.py

Pixel (row r, column c) of frame k holds r + 10 c + 100 k, so a reader that
mixes up MATLAB's column-major order fails.
"""
import os

import numpy as np
import scipy.io

OUT = "data/golden/mat"
os.makedirs(OUT, exist_ok=True)


def stack(h, w, n, dtype):
    r, c, k = np.meshgrid(np.arange(h), np.arange(w), np.arange(n), indexing="ij")
    return (r + 10 * c + 100 * k).astype(dtype)


scipy.io.savemat(f"{OUT}/stack_u16.mat", {
    "frames": stack(4, 5, 3, np.uint16),
    "gain": np.array([[2.5]]),
    "info": {"camera": "SC5000", "fps": 50.0},
})
scipy.io.savemat(f"{OUT}/stack_u16_compressed.mat", {"frames": stack(4, 5, 3, np.uint16)}, do_compression=True)
scipy.io.savemat(f"{OUT}/image_u8.mat", {"img": stack(3, 4, 1, np.uint8)[:, :, 0]})
scipy.io.savemat(f"{OUT}/stack_single.mat", {"t_celsius": stack(2, 3, 2, np.float32) + np.float32(0.25)})
scipy.io.savemat(f"{OUT}/two_vars.mat", {"small": stack(2, 2, 1, np.float64)[:, :, 0], "big": stack(6, 7, 2, np.float64)})
scipy.io.savemat(f"{OUT}/complex.mat", {"z": stack(2, 2, 2, np.float64) + 1j})
scipy.io.savemat(f"{OUT}/struct_only.mat", {"s": {"a": 1.0, "b": 2.0}})
scipy.io.savemat(f"{OUT}/cell_only.mat", {"c": np.array([np.zeros((2, 2)), np.ones((3, 3))], dtype=object)})
scipy.io.savemat(f"{OUT}/four_d.mat", {"v": np.zeros((2, 3, 4, 5), dtype=np.uint16)})
scipy.io.savemat(f"{OUT}/empty.mat", {"e": np.zeros((0, 3), dtype=np.uint16)})
scipy.io.savemat(f"{OUT}/int16.mat", {"i": stack(2, 2, 1, np.int16)[:, :, 0]})
print("wrote", sorted(os.listdir(OUT)))
