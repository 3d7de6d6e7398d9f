#!/usr/bin/env python3
"""Checks that MATLAB files written by `beadtrack convert` load in scipy with
the values of the camera files they came from (ground truth: data/ir/README.md).

    target/cv-venv/bin/python scripts/check_mat_export.py target/release/beadtrack

Exits non-zero on any mismatch. Run by .ci/run.
"""
import os
import subprocess
import sys
import tempfile

import numpy as np
import scipy.io

exe = sys.argv[1] if len(sys.argv) > 1 else "target/release/beadtrack"
failures = []


def check(what, got, want, tol):
    ok = abs(float(got) - float(want)) <= tol
    print(f"{'ok  ' if ok else 'FAIL'} {what}: {got} (want {want})")
    if not ok:
        failures.append(what)


with tempfile.TemporaryDirectory() as tmp:
    rec = os.path.join(tmp, "rec.mat")
    subprocess.run([exe, "convert", "data/ir/rec.sfmov", "-o", rec], check=True)
    f = scipy.io.loadmat(rec)["frames"]
    check("sfmov shape", f.shape == (128, 160, 35), True, 0)
    check("sfmov dtype float32", f.dtype == np.float32, True, 0)
    check("sfmov px[0,0] frame 0", f[0, 0, 0], 28.851894, 1e-5)
    check("sfmov px[64,80] frame 0", f[64, 80, 0], 28.858353, 1e-5)
    check("sfmov mean of all frames", f.astype(np.float64).mean(), 29.3902, 1e-3)

    lwir = os.path.join(tmp, "lwir.mat")
    subprocess.run([exe, "convert", "data/ir/PyradiSampleLWIR.ptw", "-o", lwir, "--name", "lwir"], check=True)
    f = scipy.io.loadmat(lwir)["lwir"]
    check("ptw shape", f.shape == (68, 75, 100), True, 0)
    check("ptw dtype uint16", f.dtype == np.uint16, True, 0)
    check("ptw px[0,0] frame 1", f[0, 0, 0], 5793, 0)
    check("ptw px[34,37] frame 1", f[34, 37, 0], 5789, 0)
    check("ptw mean frame 1", f[:, :, 0].mean(), 5792.5022, 1e-3)
    check("ptw mean frame 100", f[:, :, 99].mean(), 5791.7767, 1e-3)

    one = os.path.join(tmp, "one.mat")
    subprocess.run([exe, "convert", "data/ir/PyradiSampleLWIR.ptw", "-o", one, "--frames", "1"], check=True)
    f = scipy.io.loadmat(one)["frames"]
    check("one frame is a 2-D variable", f.shape == (68, 75), True, 0)

if failures:
    sys.exit(f"{len(failures)} checks failed: {failures}")
print("all .mat exports load in scipy with the camera files' values")
