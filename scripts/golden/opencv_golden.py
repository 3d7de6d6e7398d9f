#!/usr/bin/env python3
"""Golden test data for beadtrack-vision, with OpenCV as the oracle.

Run from the repository root:

    python3 -m venv target/cv-venv
    target/cv-venv/bin/pip install opencv-python-headless numpy
    target/cv-venv/bin/python scripts/golden/opencv_golden.py

Writes crates/beadtrack-vision/tests/golden/opencv/manifest.json plus the PNG
images it names (8-bit unless stated).  Everything is seeded, so a rerun with
the same OpenCV / numpy versions reproduces the same files byte for byte.

Synthetic IR frames come from gen_images.py of the shared bench folder,
located as ../shared/bench relative to the repository root, or via the
BEADTRACK_SHARED environment variable (the shared/ folder itself, or its
bench/ subfolder).

Besides calling OpenCV, the script re-derives most outputs with small numpy
reference implementations of the semantics documented in
scripts/golden/README.md (## OpenCV) and asserts that they agree, so that the
README's claims are machine-checked against this OpenCV build.  It also
re-runs every image operation with IPP off / optimizations off / one thread
and asserts identical results.  --no-verify skips those checks.

Coordinates everywhere: 0-based, x = column, y = row.
"""
import argparse
import glob
import json
import math
import os
import sys

import numpy as np
import cv2

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(os.path.dirname(HERE))
OUT = os.path.join(REPO, "crates", "beadtrack-vision", "tests", "golden", "opencv")
GENERATOR = "scripts/golden/opencv_golden.py"
SEED = 20250611
FLT_EPSILON = float(np.finfo(np.float32).eps)
PNG_PARAMS = [cv2.IMWRITE_PNG_COMPRESSION, 9]


# --------------------------------------------------------------------------
# locating the shared bench folder
# --------------------------------------------------------------------------
def find_bench_dir():
    cands = []
    env = os.environ.get("BEADTRACK_SHARED")
    if env:
        cands += [os.path.join(env, "bench"), env]
    cands.append(os.path.join(os.path.dirname(REPO), "shared", "bench"))
    for c in cands:
        if os.path.isfile(os.path.join(c, "gen_images.py")):
            return os.path.abspath(c)
    sys.exit("gen_images.py not found; tried: " + ", ".join(cands) +
             " (set BEADTRACK_SHARED to the shared/ folder)")


BENCH = find_bench_dir()
sys.path.insert(0, BENCH)
from gen_images import make_frame, frame_params, stretch_u8  # noqa: E402


def rng_for(section):
    """Independent deterministic stream per section."""
    return np.random.default_rng([SEED, sum(map(ord, section)) * 7919 + len(section)])


# --------------------------------------------------------------------------
# image store
# --------------------------------------------------------------------------
class Store:
    def __init__(self, out):
        self.out = out
        self.written = {}

    def put(self, name, img):
        assert img.dtype in (np.uint8, np.uint16) and img.ndim == 2, (name, img.dtype, img.shape)
        img = np.ascontiguousarray(img)
        if name in self.written:
            assert np.array_equal(self.written[name], img), name
            return name
        path = os.path.join(self.out, name)
        assert cv2.imwrite(path, img, PNG_PARAMS), path
        back = cv2.imread(path, cv2.IMREAD_UNCHANGED)
        assert back is not None and back.dtype == img.dtype and np.array_equal(back, img), path
        self.written[name] = img
        return name


def f(v):
    return float(v)


# --------------------------------------------------------------------------
# numpy reference implementations (the semantics the README documents)
# --------------------------------------------------------------------------
def ref_otsu(img):
    h = np.bincount(img.ravel(), minlength=256).astype(np.int64)
    n = img.size
    scale = 1.0 / n
    mu = 0.0
    for i in range(256):
        mu += i * float(h[i])
    mu *= scale
    mu1 = q1 = 0.0
    max_sigma = 0.0
    max_val = 0
    for i in range(256):
        p = h[i] * scale
        mu1 *= q1
        q1 += p
        q2 = 1.0 - q1
        if min(q1, q2) < FLT_EPSILON or max(q1, q2) > 1.0 - FLT_EPSILON:
            continue
        mu1 = (mu1 + i * p) / q1
        mu2 = (mu - q1 * mu1) / q2
        sigma = q1 * q2 * (mu1 - mu2) * (mu1 - mu2)
        if sigma > max_sigma:          # strict: the first (lowest) maximum wins
            max_sigma = sigma
            max_val = i
    return max_val


def ref_median3(img):
    p = np.pad(img, 1, mode="edge")            # BORDER_REPLICATE
    h, w = img.shape
    st = np.stack([p[dy:dy + h, dx:dx + w] for dy in range(3) for dx in range(3)])
    return np.sort(st, axis=0)[4]


def ref_morph(img, op, kw, kh):
    ax, ay = kw // 2, kh // 2
    h, w = img.shape

    def run(src, fill, red):
        p = np.pad(src, ((ay, kh - 1 - ay), (ax, kw - 1 - ax)), constant_values=fill)
        st = np.stack([p[j:j + h, i:i + w] for j in range(kh) for i in range(kw)])
        return red(st, axis=0)

    dil = lambda s: run(s, 0, np.max)       # outside pixels never win
    ero = lambda s: run(s, 255, np.min)
    if op == "dilate":
        return dil(img)
    if op == "erode":
        return ero(img)
    if op == "open":
        return dil(ero(img))
    if op == "close":
        return ero(dil(img))
    raise ValueError(op)


def sobel3(img):
    p = np.pad(img.astype(np.int64), 1, mode="edge")   # BORDER_REPLICATE
    h, w = img.shape
    s = lambda dy, dx: p[dy:dy + h, dx:dx + w]
    dx = (s(0, 2) + 2 * s(1, 2) + s(2, 2)) - (s(0, 0) + 2 * s(1, 0) + s(2, 0))
    dy = (s(2, 0) + 2 * s(2, 1) + s(2, 2)) - (s(0, 0) + 2 * s(0, 1) + s(0, 2))
    return dx, dy


def canny_int_thresholds(low, high, l2):
    if low > high:
        low, high = high, low
    if l2:
        low, high = min(32767.0, low), min(32767.0, high)
        if low > 0:
            low *= low
        if high > 0:
            high *= high
    return math.floor(low), math.floor(high)


def ref_canny(img, low, high, l2):
    lo, hi = canny_int_thresholds(low, high, l2)
    dx, dy = sobel3(img)
    mag = dx * dx + dy * dy if l2 else np.abs(dx) + np.abs(dy)
    h, w = img.shape
    M = np.zeros((h + 2, w + 2), np.int64)      # magnitude outside the image is 0
    M[1:-1, 1:-1] = mag
    nb = lambda oy, ox: M[1 + oy:1 + oy + h, 1 + ox:1 + ox + w]
    x = np.abs(dx)
    y = np.abs(dy) << 15
    tg22x = x * 13573                            # round(tan(22.5 deg) * 2^15)
    tg67x = tg22x + (x << 16)
    horiz = y < tg22x
    vert = (~horiz) & (y > tg67x)
    diag = (~horiz) & (~vert)
    s_neg = (dx ^ dy) < 0                        # gradient components of opposite sign
    nms = np.zeros((h, w), bool)
    nms |= horiz & (mag > nb(0, -1)) & (mag >= nb(0, 1))
    nms |= vert & (mag > nb(-1, 0)) & (mag >= nb(1, 0))
    nms |= diag & s_neg & (mag > nb(-1, 1)) & (mag > nb(1, -1))
    nms |= diag & ~s_neg & (mag > nb(-1, -1)) & (mag > nb(1, 1))
    weak = nms & (mag > lo)
    strong = weak & (mag > hi)
    n, lab = cv2.connectedComponents(weak.astype(np.uint8), connectivity=8)
    keep = np.zeros(n, bool)
    keep[np.unique(lab[strong])] = True
    keep[0] = False
    return np.where(keep[lab], 255, 0).astype(np.uint8)


def ref_hull(pts):
    """Andrew's monotone chain; strictly convex vertices, positive shoelace."""
    P = sorted(set(map(tuple, pts)))
    if len(P) <= 2:
        return [list(p) for p in P]
    cross = lambda o, a, b: (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])
    lower, upper = [], []
    for p in P:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], p) <= 0:
            lower.pop()
        lower.append(p)
    for p in reversed(P):
        while len(upper) >= 2 and cross(upper[-2], upper[-1], p) <= 0:
            upper.pop()
        upper.append(p)
    return [list(p) for p in lower[:-1] + upper[:-1]]


def same_cycle(a, b):
    if len(a) != len(b):
        return False
    if not a:
        return True
    if a[0] not in b:
        return False
    k = b.index(a[0])
    return b[k:] + b[:k] == a


def ref_min_area(pts):
    """Exact (float64) minimum area over hull-edge directions."""
    hull = np.array(ref_hull_float(pts), np.float64)
    if len(hull) < 3:
        return 0.0
    best = math.inf
    for i in range(len(hull)):
        e = hull[(i + 1) % len(hull)] - hull[i]
        L = math.hypot(*e)
        if L == 0:
            continue
        u = e / L
        v = np.array([-u[1], u[0]])
        a, b = hull @ u, hull @ v
        best = min(best, (a.max() - a.min()) * (b.max() - b.min()))
    return best


def ref_hull_float(pts):
    P = sorted(set((float(p[0]), float(p[1])) for p in pts))
    if len(P) <= 2:
        return P
    cross = lambda o, a, b: (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])
    lower, upper = [], []
    for p in P:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], p) <= 0:
            lower.pop()
        lower.append(p)
    for p in reversed(P):
        while len(upper) >= 2 and cross(upper[-2], upper[-1], p) <= 0:
            upper.pop()
        upper.append(p)
    return lower[:-1] + upper[:-1]


def box_from_rect(center, size, angle_deg):
    """Corner formula of cv::RotatedRect::points (documented in the README)."""
    t = np.float32(angle_deg) * np.float32(math.pi / 180.0)
    b = np.float32(math.cos(t)) * np.float32(0.5)
    a = np.float32(math.sin(t)) * np.float32(0.5)
    cx, cy = np.float32(center[0]), np.float32(center[1])
    w, h = np.float32(size[0]), np.float32(size[1])
    p0 = (cx - a * h - b * w, cy + b * h - a * w)
    p1 = (cx + a * h - b * w, cy - b * h - a * w)
    p2 = (2 * cx - p0[0], 2 * cy - p0[1])
    p3 = (2 * cx - p1[0], 2 * cy - p1[1])
    return np.array([p0, p1, p2, p3], np.float64)


# --------------------------------------------------------------------------
# helpers for synthetic images
# --------------------------------------------------------------------------
def gen_u8(w, h, i):
    return stretch_u8(make_frame(w, h, **frame_params(i)))


def half_plane(size, theta_deg, center, aa, lo=40, hi=200):
    yy, xx = np.mgrid[0:size, 0:size].astype(np.float64)
    t = math.radians(theta_deg)
    d = (xx - center[0]) * math.cos(t) + (yy - center[1]) * math.sin(t)
    if aa:
        cov = np.clip(d + 0.5, 0.0, 1.0)
    else:
        cov = (d > 0).astype(np.float64)
    return np.rint(lo + (hi - lo) * cov).astype(np.uint8)


def blobs(rng, h, w, sigma, frac):
    noise = rng.normal(size=(h, w)).astype(np.float32)
    k = int(2 * round(3 * sigma) + 1)
    sm = cv2.GaussianBlur(noise, (k, k), sigma, borderType=cv2.BORDER_REFLECT)
    t = np.quantile(sm, 1.0 - frac)
    return np.where(sm > t, 255, 0).astype(np.uint8)


def rand_lines(rng, h, w, n):
    img = np.zeros((h, w), np.uint8)
    for _ in range(n):
        p0 = (int(rng.integers(-5, w + 5)), int(rng.integers(-5, h + 5)))
        p1 = (int(rng.integers(-5, w + 5)), int(rng.integers(-5, h + 5)))
        cv2.line(img, p0, p1, 255, int(rng.integers(1, 4)), cv2.LINE_8)
    return img


def edge_points(edges):
    nz = cv2.findNonZero(edges)
    return [] if nz is None else nz.reshape(-1, 2).tolist()


# --------------------------------------------------------------------------
# sections
# --------------------------------------------------------------------------
def otsu_section(st, shared):
    rng = rng_for("otsu")
    imgs = []
    for (h, w) in [(8, 8), (16, 24), (32, 32), (48, 64), (96, 80)]:
        imgs.append(rng.integers(0, 256, (h, w), dtype=np.uint8))
    for (w1, m1, s1, m2, s2, h, w) in [
            (0.5, 60, 10, 180, 10, 32, 32), (0.2, 50, 15, 200, 12, 40, 48),
            (0.8, 90, 8, 140, 20, 48, 48), (0.05, 30, 5, 220, 5, 64, 64),
            (0.95, 100, 25, 230, 6, 64, 48), (0.5, 120, 30, 135, 30, 32, 64),
            (0.35, 10, 3, 245, 3, 24, 24), (0.6, 70, 40, 190, 15, 96, 96)]:
        n = h * w
        k = int(round(w1 * n))
        v = np.concatenate([rng.normal(m1, s1, k), rng.normal(m2, s2, n - k)])
        rng.shuffle(v)
        imgs.append(np.clip(np.rint(v), 0, 255).astype(np.uint8).reshape(h, w))
    for (a, b, frac, h, w) in [(0, 255, 0.5, 16, 16), (50, 200, 0.3, 20, 30),
                               (10, 11, 0.5, 12, 12), (100, 101, 0.9, 32, 16),
                               (0, 1, 0.01, 40, 40)]:
        m = rng.random((h, w)) < frac
        imgs.append(np.where(m, b, a).astype(np.uint8))
    for (vals, probs, h, w) in [((20, 120, 220), (0.3, 0.4, 0.3), 24, 24),
                                ((0, 128, 255), (0.45, 0.1, 0.45), 32, 32),
                                ((60, 61, 200), (0.4, 0.4, 0.2), 16, 40),
                                ((5, 100, 101), (0.1, 0.1, 0.8), 30, 30)]:
        imgs.append(rng.choice(np.array(vals, np.uint8), size=(h, w), p=probs))
    for (val, h, w) in [(0, 16, 16), (128, 9, 13), (255, 8, 8)]:
        imgs.append(np.full((h, w), val, np.uint8))
    imgs.append(rng.integers(120, 131, (40, 40), dtype=np.uint8))        # narrow range
    imgs.append(np.tile(np.arange(256, dtype=np.uint8), (8, 1)))         # flat histogram
    one = np.zeros((10, 10), np.uint8); one[3, 4] = 200                  # single outlier
    imgs.append(one)
    for i in range(3):                                                   # median-filtered
        imgs.append(cv2.medianBlur(imgs[5 + i], 3))
    imgs.append(cv2.medianBlur(imgs[0 + 3], 3))
    names = [st.put(f"otsu_{i:03d}.png", im) for i, im in enumerate(imgs)]
    for i in range(4):                                                   # gen frames
        names.append(shared["gen_u8"][i])
        imgs.append(shared["gen_u8_img"][i])
        names.append(shared["gen_med"][i])
        imgs.append(shared["gen_med_img"][i])
    out = []
    for name, im in zip(names, imgs):
        lvl = cv2.threshold(im, 0, 255, cv2.THRESH_BINARY | cv2.THRESH_OTSU)[0]
        assert lvl == int(lvl)
        out.append({"input": name, "level": int(lvl)})
    return out, list(zip(names, imgs))


def median_section(st):
    rng = rng_for("median3")
    shapes = [(3, 3), (4, 3), (3, 4), (5, 5), (3, 8), (7, 3), (8, 8), (9, 13), (13, 9),
              (16, 16), (17, 31), (24, 32), (31, 17), (32, 32), (40, 25), (48, 64),
              (64, 48), (48, 48), (20, 64), (64, 20)]   # (h, w); 64x48 means w=64,h=48
    cases = []
    for i, (h, w) in enumerate(shapes):
        kind = i % 5
        if kind == 0:
            im = rng.integers(0, 256, (h, w), dtype=np.uint8)
        elif kind == 1:                                   # gradient + salt and pepper
            yy, xx = np.mgrid[0:h, 0:w]
            im = np.clip(20 + 200 * (xx + yy) / max(1, h + w - 2), 0, 255).astype(np.uint8)
            m = rng.random((h, w))
            im[m < 0.08] = 0
            im[m > 0.92] = 255
        elif kind == 2:                                   # checkerboard / stripes
            yy, xx = np.mgrid[0:h, 0:w]
            im = np.where(((xx // (1 + i % 3)) + (yy // (1 + i % 2))) % 2 == 0, 30, 220).astype(np.uint8)
        elif kind == 3:                                   # few levels
            im = rng.choice(np.array([0, 7, 128, 129, 255], np.uint8), size=(h, w))
        else:                                             # smooth blobs + noise
            im = cv2.GaussianBlur(rng.integers(0, 256, (h, w), dtype=np.uint8), (5, 5), 1.5)
            im = np.clip(im.astype(int) + rng.integers(-20, 21, (h, w)), 0, 255).astype(np.uint8)
        o = cv2.medianBlur(im, 3)
        cases.append({"input": st.put(f"median3_{i:03d}_in.png", im),
                      "output": st.put(f"median3_{i:03d}_out.png", o)})
    return cases


MORPH_OPS = {"dilate": cv2.MORPH_DILATE, "erode": cv2.MORPH_ERODE,
             "open": cv2.MORPH_OPEN, "close": cv2.MORPH_CLOSE}


def cv_morph(img, op, kw, kh):
    k = cv2.getStructuringElement(cv2.MORPH_RECT, (kw, kh))
    if op == "dilate":
        return cv2.dilate(img, k)
    if op == "erode":
        return cv2.erode(img, k)
    return cv2.morphologyEx(img, MORPH_OPS[op], k)


def morph_section(st):
    rng = rng_for("morph")
    ops = ["dilate", "erode", "open", "close"]
    base_k = [(1, 1), (3, 3), (5, 5), (3, 7), (6, 4), (4, 6)]
    extra_k = [(2, 2), (7, 3), (1, 5), (5, 1), (8, 3), (2, 7), (4, 4), (9, 9)]
    cases = []
    for i in range(40):
        if i < 24:
            op, (kw, kh) = ops[i % 4], base_k[i // 4]
        else:
            op, (kw, kh) = ops[i % 4], extra_k[(i - 24) // 2]
        h, w = int(rng.integers(16, 81)), int(rng.integers(16, 81))
        kind = i % 3
        if kind == 0:
            im = blobs(rng, h, w, float(rng.uniform(1.0, 3.0)), float(rng.uniform(0.2, 0.6)))
        elif kind == 1:
            im = rand_lines(rng, h, w, int(rng.integers(2, 7)))
        else:
            im = np.where(rng.random((h, w)) < 0.05, 255, 0).astype(np.uint8)   # sparse dots
            im[0, :] = 255 if i % 2 else 0            # something touching the border
            im[:, -1] = 255 if i % 4 == 2 else im[:, -1]
        o = cv_morph(im, op, kw, kh)
        cases.append({"input": st.put(f"morph_{i:03d}_in.png", im), "op": op,
                      "kernel_w": kw, "kernel_h": kh,
                      "output": st.put(f"morph_{i:03d}_out.png", o)})
    return cases


def canny_section(st, shared):
    rng = rng_for("canny")
    items = []   # (name, img, low, high, l2)
    thr_sets = [(100.0, 300.0), (50.0, 150.0), (150.0, 400.0), (20.0, 60.0)]
    # (a) step edges, 8 directions, hard and anti-aliased
    k = 0
    for aa in (False, True):
        for d in range(8):
            theta = 45 * d
            center = (24.3, 23.6) if aa else (24.0, 24.0)
            im = half_plane(48, theta, center, aa)
            name = st.put(f"canny_step{theta:03d}_{'aa' if aa else 'hard'}.png", im)
            lo, hi = thr_sets[k % 4]
            k += 1
            for l2 in (False, True):
                items.append((name, im, lo, hi, l2))
    # (b) discs and rectangles
    shapes = []
    im = np.full((48, 48), 30, np.uint8); cv2.circle(im, (24, 23), 12, 210, -1, cv2.LINE_8)
    shapes.append(("canny_disc_hard.png", im, 100.0, 250.0))
    im = np.full((64, 64), 180, np.uint8)
    cv2.circle(im, (31 * 16 + 5, 33 * 16 + 9), 17 * 16 + 3, 60, -1, cv2.LINE_AA, shift=4)
    shapes.append(("canny_disc_aa.png", im, 60.0, 180.0))
    im = np.full((40, 56), 50, np.uint8); cv2.rectangle(im, (10, 8), (41, 29), 190, -1)
    shapes.append(("canny_rect_axis.png", im, 80.0, 200.0))
    im = np.full((64, 64), 20, np.uint8)
    box = cv2.boxPoints(((32.3, 31.7), (36.0, 18.0), -30.0))
    cv2.fillPoly(im, [np.rint(box * 16).astype(np.int32)], 230, cv2.LINE_AA, shift=4)
    shapes.append(("canny_rect_rot.png", im, 90.0, 270.0))
    im = np.full((64, 48), 90, np.uint8)
    cv2.circle(im, (20, 40), 9, 170, -1); cv2.rectangle(im, (25, 5), (44, 25), 10, -1)
    im = np.clip(im.astype(int) + rng.normal(0, 6, im.shape), 0, 255).astype(np.uint8)
    shapes.append(("canny_mixed_noisy.png", im, 70.0, 160.0))
    im = np.full((16, 16), 40, np.uint8); cv2.circle(im, (8, 7), 3, 200, -1)
    shapes.append(("canny_disc_small.png", im, 100.0, 300.0))
    for name, im, lo, hi in shapes:
        st.put(name, im)
        for l2 in (False, True):
            items.append((name, im, lo, hi, l2))
    # (c) gen frames: median-filtered u8 stretch, high = Otsu level, low = 0.4*high
    for i in range(4):
        im = shared["gen_med_img"][i]
        t = cv2.threshold(im, 0, 255, cv2.THRESH_BINARY | cv2.THRESH_OTSU)[0]
        for l2 in (False, True):
            items.append((shared["gen_med"][i], im, 0.4 * t, t, l2))
    # (d) low = 0, and low > high (OpenCV swaps)
    items.append(("canny_step045_aa.png", st.written["canny_step045_aa.png"], 0.0, 200.0, False))
    items.append(("canny_mixed_noisy.png", st.written["canny_mixed_noisy.png"], 0.0, 120.0, True))
    items.append(("canny_disc_aa.png", st.written["canny_disc_aa.png"], 200.0, 40.0, False))
    # (e) magnitudes exactly at the thresholds: vertical hard step, contrast 160 in the
    #     top half (L1 magnitude 640) and 100 in the bottom half (400), one connected edge
    im = np.full((48, 48), 40, np.uint8)
    im[:24, 24:] = 200
    im[24:, 24:] = 140
    name = st.put("canny_twostep.png", im)
    for lo, hi, l2 in ((100.0, 640.0, False),    # only the junction corner (|dx|+|dy| > 640) is strong
                       (400.0, 639.0, False),    # bottom half m == low: not kept
                       (399.0, 639.0, False),    # bottom half kept via hysteresis
                       (400.0, 639.0, True),     # L2: 400^2 == 160000 == m: not kept
                       (399.5, 639.0, True),     # L2: floor(399.5^2) = 159600 < m: kept
                       (100.0, 640.0, True)):    # L2: nothing exceeds 640^2: empty
        items.append((name, im, lo, hi, l2))
    cases, small_edges = [], []
    for j, (name, im, lo, hi, l2) in enumerate(items):
        e = cv2.Canny(im, lo, hi, apertureSize=3, L2gradient=l2)
        on = st.put(f"canny_{j:03d}_out.png", e)
        cases.append({"input": name, "low": f(lo), "high": f(hi), "l2gradient": bool(l2), "output": on})
        if max(im.shape) <= 96:
            small_edges.append(edge_points(e))
    return cases, items, small_edges


def hull_section(edge_sets):
    rng = rng_for("hull")
    sets = []
    for _ in range(120):                                   # small boxes: duplicates, collinear
        n = int(rng.integers(3, 41))
        bw, bh = int(rng.integers(2, 9)), int(rng.integers(2, 9))
        ox, oy = int(rng.integers(0, 100)), int(rng.integers(0, 100))
        p = np.stack([rng.integers(0, bw + 1, n) + ox, rng.integers(0, bh + 1, n) + oy], 1)
        sets.append(p.tolist())
    for i in range(30):                                    # all collinear
        dx, dy = [(1, 0), (0, 1), (1, 1), (1, -1), (2, 1), (-1, 3), (3, -2)][i % 7]
        n = int(rng.integers(2, 15))
        t = rng.integers(-10, 11, n)
        x0, y0 = int(rng.integers(20, 60)), int(rng.integers(20, 60))
        sets.append([[int(x0 + k * dx), int(y0 + k * dy)] for k in t])
    for i in range(10):                                    # one point (possibly repeated)
        p = [int(rng.integers(0, 50)), int(rng.integers(0, 50))]
        sets.append([p] * (1 + i % 3))
    for i in range(15):                                    # two points
        p = [int(rng.integers(0, 30)), int(rng.integers(0, 30))]
        q = p if i % 5 == 0 else [int(rng.integers(0, 30)), int(rng.integers(0, 30))]
        sets.append([p, q])
    for i in range(15):                                    # three points
        if i % 3 == 0:
            a = [int(rng.integers(0, 20)), int(rng.integers(0, 20))]
            d = [int(rng.integers(-3, 4)), int(rng.integers(-3, 4))]
            sets.append([a, [a[0] + d[0], a[1] + d[1]], [a[0] + 2 * d[0], a[1] + 2 * d[1]]])
        else:
            sets.append(rng.integers(0, 20, (3, 2)).tolist())
    for i in range(20):                                    # grid points
        gw, gh = int(rng.integers(1, 7)), int(rng.integers(1, 7))
        sx, sy = int(rng.integers(1, 4)), int(rng.integers(1, 4))
        g = [[x * sx + 5, y * sy + 7] for y in range(gh) for x in range(gw)]
        if i % 2:
            keep = rng.random(len(g)) < 0.6
            g = [p for p, kk in zip(g, keep) if kk] or g[:1]
        if i % 3 == 0:
            g = [g[k] for k in rng.permutation(len(g))]
        sets.append(g)
    for _ in range(50):                                    # larger random sets
        n = int(rng.integers(3, 101))
        sets.append(rng.integers(0, 201, (n, 2)).tolist())
    sets += [e for e in edge_sets if e]                    # canny edge pixels
    out = []
    for p in sets:
        h = cv2.convexHull(np.array(p, np.int32).reshape(-1, 1, 2), clockwise=False, returnPoints=True)
        out.append({"points": [list(map(int, q)) for q in p], "hull": h.reshape(-1, 2).tolist()})
    return out


def quant(v, q):
    return (np.round(np.asarray(v, np.float64) * q) / q).astype(np.float32)


def rect_dict(r, box=True):
    (cx, cy), (w, h), a = r
    d = {"center": [f(cx), f(cy)], "size": [f(w), f(h)], "angle": f(a), "area": f(w) * f(h)}
    if box:
        d["box"] = cv2.boxPoints(r).astype(np.float64).tolist()
    return d


def mar_section(edge_sets):
    rng = rng_for("min_area_rect")
    sets = []
    for _ in range(190):                                   # uniform, quantized to 1/16
        n = int(rng.integers(3, 61))
        s = rng.uniform(1, 120)
        sets.append(quant(rng.uniform(-s, s, (n, 2)) + rng.uniform(0, 300, 2), 16))
    for _ in range(30):                                    # raw float32
        n = int(rng.integers(3, 61))
        sets.append((rng.uniform(0, 1, (n, 2)) * rng.uniform(0.5, 500)).astype(np.float32))
    fixed = [0.0, 45.0, 90.0, -45.0, 30.0, 135.0]
    for i in range(150):                                   # elongated Gaussian clouds
        n = int(rng.integers(3, 61))
        ang = math.radians(fixed[i] if i < len(fixed) else rng.uniform(-180, 180))
        sx, sy = rng.uniform(2, 40), rng.uniform(0.2, 8)
        p = rng.normal(size=(n, 2)) * [sx, sy]
        c, s = math.cos(ang), math.sin(ang)
        p = p @ np.array([[c, s], [-s, c]]) + rng.uniform(0, 200, 2)
        sets.append(quant(p, 32))
    for i in range(80):                                    # integer grid points
        n = int(rng.integers(3, 40))
        bw, bh = int(rng.integers(1, 12)), int(rng.integers(1, 12))
        p = np.stack([rng.integers(0, bw + 1, n), rng.integers(0, bh + 1, n)], 1) + rng.integers(0, 50, 2)
        if i % 10 == 0:
            p[:, 1] = p[0, 1]                              # collinear (horizontal)
        if i % 10 == 5:
            p[:, 0] = p[0, 0]                              # collinear (vertical)
        sets.append(p.astype(np.float32))
    for p in ([[1, 1], [1, 1], [1, 1]], [[0, 0], [1, 1], [2, 2]], [[0, 0], [10, 0], [10, 4], [0, 4]],
              [[0, 0], [4, 0], [4, 10], [0, 10]], [[0, 0], [3, 0], [3, 3], [0, 3]],
              [[5, 5], [6, 5], [5, 5]], [[0, 0], [10, 10], [8, 12], [-2, 2]]):
        sets.append(np.array(p, np.float32))
    sets += [np.array(e, np.float32) for e in edge_sets if len(e) >= 3]
    out = []
    for p in sets:
        p = np.asarray(p, np.float32).reshape(-1, 2)
        r = cv2.minAreaRect(p.reshape(-1, 1, 2))
        d = {"points": p.astype(np.float64).tolist()}
        d.update(rect_dict(r))
        out.append(d)
    return out


def moments_section(st):
    rng = rng_for("moments")
    imgs = []
    for i, ang in enumerate([0, 15, 30, 45, 60, 90, 120, 150, 172]):
        im = np.zeros((64, 80), np.uint8)
        axes = (int(rng.integers(10, 30)), int(rng.integers(4, 12)))
        cv2.ellipse(im, (40 + i % 3, 32 - i % 2), axes, ang, 0, 360, 255, -1)
        imgs.append(im)
    im = np.zeros((48, 48), np.uint8); cv2.rectangle(im, (5, 10), (40, 20), 255, -1); imgs.append(im)
    im = np.zeros((48, 48), np.uint8); cv2.rectangle(im, (12, 3), (20, 44), 255, -1); imgs.append(im)
    for ang in (20.0, -35.0, 65.0):
        im = np.zeros((64, 64), np.uint8)
        box = cv2.boxPoints(((32.0, 32.0), (40.0, 12.0), ang))
        cv2.fillPoly(im, [np.rint(box).astype(np.int32)], 255)
        imgs.append(im)
    for (p0, p1) in [((3, 5), (60, 5)), ((10, 2), (10, 50)), ((2, 2), (50, 50)),
                     ((5, 40), (60, 10)), ((30, 3), (36, 60))]:
        im = np.zeros((64, 64), np.uint8); cv2.line(im, p0, p1, 255, 1); imgs.append(im)
    im = np.zeros((16, 16), np.uint8); im[5, 9] = 255; imgs.append(im)       # single pixel
    im = blobs(rng, 40, 56, 2.5, 0.3); imgs.append(im)                       # irregular
    im = np.zeros((12, 12), np.uint8); imgs.append(im)                       # empty
    out = []
    for i, im in enumerate(imgs):
        m = cv2.moments(im, binaryImage=True)
        out.append({"input": st.put(f"moments_{i:03d}.png", im),
                    "m00": m["m00"], "m10": m["m10"], "m01": m["m01"],
                    "mu20": m["mu20"], "mu11": m["mu11"], "mu02": m["mu02"],
                    "orientation_rad": 0.5 * math.atan2(2 * m["mu11"], m["mu20"] - m["mu02"])})
    return out


def pipeline_run(img):
    """bench_opencv.py Pipeline.run, step for step, keeping intermediates."""
    h, w = img.shape
    x0, x1 = int(0.20 * w), int(0.97 * w)
    y0, y1 = int(0.03 * h), int(0.97 * h)
    crop = img[y0:y1, x0:x1]
    mn, mx, _, _ = cv2.minMaxLoc(crop)
    mn, mx = int(mn), int(mx)
    hist = cv2.calcHist([crop], [0], None, [mx - mn + 1], [mn, mx + 1])
    cdf = np.cumsum(hist.ravel())
    n = cdf[-1]
    lo = mn + int(np.searchsorted(cdf, 0.01 * n, side="right"))
    hi = mn + int(np.searchsorted(cdf, 0.99 * n, side="left"))
    if hi <= lo:
        hi = lo + 1
    u8 = cv2.convertScaleAbs(cv2.subtract(crop, lo), alpha=255.0 / (hi - lo))
    med = cv2.medianBlur(u8, 3)
    thr, mask = cv2.threshold(med, 0, 255, cv2.THRESH_BINARY | cv2.THRESH_OTSU)
    edges = cv2.Canny(med, 0.4 * thr, thr)
    pts = cv2.findNonZero(edges)
    hull = cv2.convexHull(pts) if pts is not None else None
    rect = cv2.minAreaRect(hull) if hull is not None else None
    return dict(roi=[x0, y0, x1, y1], crop=crop, lo=lo, hi=hi, u8=u8, med=med, thr=thr,
                edges=edges, pts=pts, hull=hull, rect=rect)


def pipeline_section(st):
    import bench_opencv
    frames = [(320, 256, i) for i in range(4)] + [(640, 512, i) for i in range(2)]
    out, runs = [], []
    for k, (w, h, i) in enumerate(frames):
        img = make_frame(w, h, **frame_params(i))
        r = pipeline_run(img)
        # cross-check against the benchmark's own Pipeline.run
        b = bench_opencv.Pipeline(w, h).run(img, np.zeros(len(bench_opencv.STAGES) + 1, np.int64))
        assert (b["thr"], b["lo"], b["hi"]) == (r["thr"], r["lo"], r["hi"]), (b, r["thr"])
        assert b["n_edges"] == len(r["pts"]) and b["n_hull"] == len(r["hull"]) and b["rect"] == r["rect"]
        tag = f"pipeline_{w}x{h}_{i}"
        out.append({"input": st.put(tag + "_u16.png", img), "width": w, "height": h,
                    "roi": r["roi"], "lo": r["lo"], "hi": r["hi"], "otsu": f(r["thr"]),
                    "n_edges": len(r["pts"]), "hull": r["hull"].reshape(-1, 2).tolist(),
                    "rect": rect_dict(r["rect"], box=False),
                    "median_png": st.put(tag + "_median.png", r["med"]),
                    "edges_png": st.put(tag + "_edges.png", r["edges"])})
        runs.append(r)
    return out, runs


# --------------------------------------------------------------------------
# verification
# --------------------------------------------------------------------------
class Checker:
    def __init__(self):
        self.n = 0
        self.fail = []

    def ok(self, cond, what):
        self.n += 1
        if not cond:
            self.fail.append(what)


def verify(st, man, otsu_imgs, canny_items, runs):
    ck = Checker()
    img = lambda name: st.written[name]
    for c, (name, im) in zip(man["otsu"], otsu_imgs):
        ck.ok(ref_otsu(im) == c["level"], f"otsu {name}")
    for c in man["median3"]:
        ck.ok(np.array_equal(ref_median3(img(c["input"])), img(c["output"])), f"median {c['input']}")
    for c in man["morph"]:
        r = ref_morph(img(c["input"]), c["op"], c["kernel_w"], c["kernel_h"])
        ck.ok(np.array_equal(r, img(c["output"])), f"morph {c['input']} {c['op']}")
    for c in man["canny"]:
        r = ref_canny(img(c["input"]), c["low"], c["high"], c["l2gradient"])
        ck.ok(np.array_equal(r, img(c["output"])), f"canny {c['output']}")
        # non-integer thresholds must not sit on a 1-ulp knife edge (a JSON parser
        # may be 1 ulp off on long decimals; integer-valued ones parse exactly)
        for v in (c["low"], c["high"]):
            if v == math.floor(v):
                continue
            for nv in (math.nextafter(v, -math.inf), math.nextafter(v, math.inf)):
                a = canny_int_thresholds(v, v, c["l2gradient"])
                b = canny_int_thresholds(nv, nv, c["l2gradient"])
                ck.ok(a == b, f"canny ulp-sensitive threshold {v}")
    for c in man["hull"]:
        ref = ref_hull(c["points"])
        ck.ok(same_cycle(ref, c["hull"]), f"hull {c['points'][:4]}...")
        hp = c["hull"]
        if len(hp) >= 3:
            area2 = sum(hp[i][0] * hp[(i + 1) % len(hp)][1] - hp[(i + 1) % len(hp)][0] * hp[i][1]
                        for i in range(len(hp)))
            ck.ok(area2 > 0, "hull orientation")
    worst = 0.0
    for c in man["min_area_rect"]:
        a = c["angle"]
        ck.ok(-90.0 <= a < 0.0, f"minAreaRect angle range {a}")
        box = np.array(c["box"])
        ck.ok(np.allclose(box, box_from_rect(c["center"], c["size"], a), atol=1e-3), "boxPoints formula")
        p = np.array(c["points"])
        t = math.radians(a)
        u = np.array([math.cos(t), math.sin(t)])
        v = np.array([-math.sin(t), math.cos(t)])
        pu, pv = p @ u, p @ v
        scale = max(1.0, float(np.abs(p).max()))
        ck.ok(abs((pu.max() - pu.min()) - c["size"][0]) <= 1e-4 * scale, "width along (cos a, sin a)")
        ck.ok(abs((pv.max() - pv.min()) - c["size"][1]) <= 1e-4 * scale, "height along (-sin a, cos a)")
        ref = ref_min_area(c["points"])
        worst = max(worst, abs(c["area"] - ref) / max(1.0, ref))
    ck.ok(worst < 1e-4, f"minAreaRect area vs exact optimum (worst rel {worst:.2e})")
    ck.worst_area = worst
    for c in man["moments"]:
        b = (img(c["input"]) > 0)
        ys, xs = np.nonzero(b)
        m00 = float(len(xs))
        ck.ok(c["m00"] == m00 and c["m10"] == xs.sum() and c["m01"] == ys.sum(), "raw moments")
        if m00:
            cx, cy = xs.mean(), ys.mean()
            for key, val in (("mu20", ((xs - cx) ** 2).sum()), ("mu11", ((xs - cx) * (ys - cy)).sum()),
                             ("mu02", ((ys - cy) ** 2).sum())):
                ck.ok(abs(c[key] - val) <= 1e-9 * max(1.0, abs(val)) + 1e-6, f"central moment {key}")
    for c, r in zip(man["pipeline"], runs):
        crop = r["crop"].astype(np.int64)
        vals = np.sort(crop.ravel())
        n = vals.size
        cnt = lambda k: np.searchsorted(vals, k, side="right")       # #pixels <= k
        lo = next(k for k in range(vals[0], vals[-1] + 1) if cnt(k) > 0.01 * n)
        hi = next(k for k in range(vals[0], vals[-1] + 1) if cnt(k) >= 0.99 * n)
        ck.ok((lo, max(hi, lo + 1)) == (c["lo"], c["hi"]), "stretchlim (float64 recompute)")
        alpha = np.float32(255.0 / (c["hi"] - c["lo"]))
        adj = np.maximum(crop - c["lo"], 0).astype(np.float32) * alpha
        adj = np.clip(np.rint(adj), 0, 255).astype(np.uint8)          # rint = ties to even
        ck.ok(np.array_equal(adj, r["u8"]), "imadjust (float32 multiply, round half even)")
        ck.ok(np.array_equal(ref_median3(r["u8"]), r["med"]), "pipeline median")
        ck.ok(ref_otsu(r["med"]) == c["otsu"], "pipeline otsu")
        ck.ok(np.array_equal(ref_canny(r["med"], 0.4 * c["otsu"], c["otsu"], False), r["edges"]),
              "pipeline canny")
        ck.ok(same_cycle(ref_hull(r["pts"].reshape(-1, 2).tolist()), c["hull"]), "pipeline hull")
        p = r["pts"].reshape(-1, 2).astype(np.float32)
        ck.ok(cv2.minAreaRect(p) == r["rect"], "minAreaRect(hull) == minAreaRect(all edge points)")
    # the same image results with IPP off, optimizations off, and one thread
    base = dict(ipp=cv2.ipp.useIPP(), opt=cv2.useOptimized(), thr=cv2.getNumThreads())
    for ipp, opt, thr in ((False, True, base["thr"]), (True, True, 1), (False, False, 1)):
        cv2.ipp.setUseIPP(ipp); cv2.setUseOptimized(opt); cv2.setNumThreads(thr)
        cfg = f"ipp={ipp} opt={opt} threads={thr}"
        for c, (name, im) in zip(man["otsu"], otsu_imgs):
            ck.ok(cv2.threshold(im, 0, 255, cv2.THRESH_BINARY | cv2.THRESH_OTSU)[0] == c["level"], f"otsu {cfg}")
        for c in man["median3"]:
            ck.ok(np.array_equal(cv2.medianBlur(img(c["input"]), 3), img(c["output"])), f"median {cfg}")
        for c in man["morph"]:
            ck.ok(np.array_equal(cv_morph(img(c["input"]), c["op"], c["kernel_w"], c["kernel_h"]),
                                 img(c["output"])), f"morph {cfg}")
        for c in man["canny"]:
            e = cv2.Canny(img(c["input"]), c["low"], c["high"], apertureSize=3, L2gradient=c["l2gradient"])
            ck.ok(np.array_equal(e, img(c["output"])), f"canny {cfg}")
        for c in man["pipeline"]:
            r = pipeline_run(img(c["input"]))
            ck.ok(np.array_equal(r["edges"], img(c["edges_png"])) and r["lo"] == c["lo"], f"pipeline {cfg}")
    cv2.ipp.setUseIPP(base["ipp"]); cv2.setUseOptimized(base["opt"]); cv2.setNumThreads(base["thr"])
    return ck


# --------------------------------------------------------------------------
# output
# --------------------------------------------------------------------------
def dump_manifest(man, path):
    parts = []
    for k, v in man.items():
        if isinstance(v, list):
            body = ",\n".join("  " + json.dumps(e, separators=(",", ":")) for e in v)
            parts.append(f"{json.dumps(k)}: [\n{body}\n]" if v else f"{json.dumps(k)}: []")
        else:
            parts.append(f"{json.dumps(k)}: {json.dumps(v)}")
    text = "{\n" + ",\n".join(parts) + "\n}\n"
    json.loads(text)
    with open(path, "w") as fh:
        fh.write(text)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--no-verify", action="store_true", help="skip the reference/config checks")
    a = ap.parse_args()

    os.makedirs(OUT, exist_ok=True)
    for old in glob.glob(os.path.join(OUT, "*.png")) + [os.path.join(OUT, "manifest.json")]:
        if os.path.exists(old):
            os.remove(old)
    st = Store(OUT)

    shared = {"gen_u8": [], "gen_u8_img": [], "gen_med": [], "gen_med_img": []}
    for i in range(4):
        u8 = gen_u8(320, 256, i)
        med = cv2.medianBlur(u8, 3)
        shared["gen_u8"].append(st.put(f"gen_320x256_{i}_u8.png", u8))
        shared["gen_u8_img"].append(u8)
        shared["gen_med"].append(st.put(f"gen_320x256_{i}_u8_median3.png", med))
        shared["gen_med_img"].append(med)

    otsu, otsu_imgs = otsu_section(st, shared)
    median3 = median_section(st)
    morph = morph_section(st)
    canny, canny_items, edge_sets = canny_section(st, shared)
    hull = hull_section(edge_sets)
    mar = mar_section(edge_sets)
    moments = moments_section(st)
    pipeline, runs = pipeline_section(st)

    man = {"generator": GENERATOR, "opencv_version": cv2.__version__, "numpy_version": np.__version__,
           "otsu": otsu, "median3": median3, "morph": morph, "canny": canny, "hull": hull,
           "min_area_rect": mar, "moments": moments, "pipeline": pipeline}
    dump_manifest(man, os.path.join(OUT, "manifest.json"))

    sizes = {k: len(v) for k, v in man.items() if isinstance(v, list)}
    total = sum(os.path.getsize(os.path.join(OUT, x)) for x in os.listdir(OUT))
    print(f"OpenCV {cv2.__version__}, numpy {np.__version__}; bench dir {BENCH}")
    print("cases:", ", ".join(f"{k} {n}" for k, n in sizes.items()))
    print(f"wrote {len(st.written)} PNGs + manifest.json to {os.path.relpath(OUT, REPO)} ({total / 1e6:.2f} MB)")

    if not a.no_verify:
        ck = verify(st, man, otsu_imgs, canny_items, runs)
        print(f"verification: {ck.n - len(ck.fail)}/{ck.n} checks passed "
              f"(minAreaRect area vs float64 optimum: worst relative difference {ck.worst_area:.1e})")
        if ck.fail:
            for x in ck.fail[:40]:
                print("  FAIL:", x)
            sys.exit(1)


if __name__ == "__main__":
    main()
