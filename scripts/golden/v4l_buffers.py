#!/usr/bin/env python3
"""Golden V4L2 capture buffers for beadtrack-camera's conversion test.

Writes crates/beadtrack-camera/tests/golden/: for each of GREY, Y16 and YUYV,
a raw buffer laid out as a V4L2 driver hands it over (rows of `bytesperline`
bytes, padded past the pixels, as UVC drivers pad to 32-byte lines), and the
luminance OpenCV takes from it (cv2.COLOR_YUV2GRAY_YUYV for YUYV), as a PNG.
The picture is a warm bead on a cooler plate with seeded noise, converted to
YUYV by OpenCV (COLOR_BGR2YUV_YUYV), so the chroma bytes are real ones.

    target/cv-venv/bin/python scripts/golden/v4l_buffers.py
"""
import json
import pathlib

import cv2
import numpy as np

OUT = pathlib.Path(__file__).resolve().parents[2] / "crates/beadtrack-camera/tests/golden"
W, H = 60, 40  # 60 px: YUYV lines of 120 bytes, padded to 128


def scene():
    rng = np.random.default_rng(11)
    y, x = np.mgrid[0:H, 0:W]
    bead = np.exp(-(((y - 0.4 * x - 8) / 4.0) ** 2))
    grey = 60 + 150 * bead + rng.normal(0, 6, (H, W))
    bgr = np.stack([grey * 0.9, grey, grey * 1.1 + 10 * np.sin(x / 5.0)], axis=-1)
    return np.clip(grey, 0, 255).astype(np.uint8), np.clip(bgr, 0, 255).astype(np.uint8)


def padded(rows: np.ndarray, bytesperline: int) -> bytes:
    raw = rows.reshape(H, -1).view(np.uint8)
    pad = np.full((H, bytesperline - raw.shape[1]), 0xA5, np.uint8)  # junk the reader must skip
    return np.hstack([raw, pad]).tobytes()


def main():
    OUT.mkdir(parents=True, exist_ok=True)
    grey, bgr = scene()
    manifest = {"opencv": cv2.__version__, "numpy": np.__version__, "width": W, "height": H, "cases": []}

    (OUT / "grey.raw").write_bytes(padded(grey, 64))
    cv2.imwrite(str(OUT / "grey.luma.png"), grey)
    manifest["cases"].append({"fourcc": "GREY", "raw": "grey.raw", "bytesperline": 64, "luma": "grey.luma.png"})

    y16 = (grey.astype(np.uint16) * 64 + np.arange(W, dtype=np.uint16)[None, :]).astype("<u2")  # 14-bit counts
    (OUT / "y16.raw").write_bytes(padded(y16, 128))
    cv2.imwrite(str(OUT / "y16.luma.png"), y16)
    manifest["cases"].append({"fourcc": "Y16 ", "raw": "y16.raw", "bytesperline": 128, "luma": "y16.luma.png"})

    yuyv = cv2.cvtColor(bgr, cv2.COLOR_BGR2YUV_YUYV)  # H x W x 2
    (OUT / "yuyv.raw").write_bytes(padded(yuyv, 128))
    luma = cv2.cvtColor(yuyv, cv2.COLOR_YUV2GRAY_YUYV)
    assert luma.shape == (H, W)
    assert (luma == yuyv[:, :, 0]).all(), "OpenCV's YUYV luminance is the Y bytes"
    cv2.imwrite(str(OUT / "yuyv.luma.png"), luma)
    manifest["cases"].append({"fourcc": "YUYV", "raw": "yuyv.raw", "bytesperline": 128, "luma": "yuyv.luma.png"})

    (OUT / "manifest.json").write_text(json.dumps(manifest, indent=1) + "\n")
    print(f"wrote {len(manifest['cases'])} cases to {OUT}")


if __name__ == "__main__":
    main()
