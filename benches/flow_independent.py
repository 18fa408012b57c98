#!/usr/bin/env python3
"""Optical flow on pairs openvo's renderer did not make: real camera images (the KITTI 06 clip's and
the 7-Scenes stretch's) each warped by OpenCV onto a second view with a known homography, the one
a plane induces under a camera motion drawn at random (turns of up to 2 deg, translations of up to
6 % of the plane's distance, the plane tilted up to 30 deg), so the exact flow is known at every
pixel. Side by side in one run: openvo's presets (`openvo flow`) and OpenCV's DIS presets, mean
end-point error over the pixels whose target stays in view, and time per pair (both 2 threads).

Usage: benches/flow_independent.py OPENVO_BINARY [PAIRS_PER_CLIP]
Needs numpy and opencv-python-headless.
"""
import os
import re
import subprocess
import sys
import tempfile
import time

import cv2
import numpy as np

from flow_vs_opencv import read_flo

SHARED = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "shared", "data")
CLIPS = [
    # (label, folder of images, focal length px, principal point)
    ("KITTI 06 clip (1226x370)", os.path.join(SHARED, "kitti", "06_f0000-0050", "image_0"), 707.09, (601.89, 183.11)),
    ("7-Scenes stretch (640x480)", os.path.join(SHARED, "7scenes", "redkitchen_f0000-0598_15hz", "image_2"), 585.0,
     (320.0, 240.0)),
]


def rotation(axis_angle):
    r, _ = cv2.Rodrigues(np.asarray(axis_angle, dtype=np.float64).reshape(3, 1))
    return r


def random_homography(rng, f, c):
    """The homography a plane at unit distance (normal tilted up to 30 deg off the optical axis)
    induces under a turn of up to 2 deg and a translation of up to 0.06 of its distance."""
    k = np.array([[f, 0, c[0]], [0, f, c[1]], [0, 0, 1.0]])
    turn = rotation(rng.uniform(-1, 1, 3) * np.radians([1.0, 2.0, 1.0]))
    t = rng.uniform(-1, 1, 3) * np.array([0.03, 0.02, 0.06])
    tilt = rotation(rng.uniform(-1, 1, 3) * np.radians([30.0, 30.0, 0.0]))
    n = tilt @ np.array([0.0, 0.0, 1.0])
    # x2 ~ K (R - t n^T / d) K^-1 x1, d = 1 (points X with n.X = 1).
    return k @ (turn - np.outer(t, n)) @ np.linalg.inv(k)


def exact_flow(h_mat, w, h):
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float64)
    p = np.stack([xs, ys, np.ones_like(xs)], axis=-1) @ h_mat.T
    tx, ty = p[..., 0] / p[..., 2], p[..., 1] / p[..., 2]
    flow = np.stack([tx - xs, ty - ys], axis=-1)
    valid = (p[..., 2] > 0) & (tx >= 0) & (tx <= w - 1) & (ty >= 0) & (ty <= h - 1)
    return flow, valid


def write_pair(img, h_mat, tmp, name):
    h, w = img.shape
    second = cv2.warpPerspective(img, h_mat, (w, h), flags=cv2.INTER_CUBIC, borderMode=cv2.BORDER_REFLECT101)
    a, b = os.path.join(tmp, f"{name}_a.png"), os.path.join(tmp, f"{name}_b.png")
    cv2.imwrite(a, img)
    cv2.imwrite(b, second)
    return a, b, second


def main():
    binary = sys.argv[1]
    pairs = int(sys.argv[2]) if len(sys.argv) > 2 else 6
    cv2.setNumThreads(2)
    rng = np.random.default_rng(2026)
    with tempfile.TemporaryDirectory() as tmp:
        for label, folder, f, c in CLIPS:
            if not os.path.isdir(folder):
                continue
            names = sorted(os.listdir(folder))
            picks = np.linspace(0, len(names) - 1, pairs).astype(int)
            rows = {}
            magnitudes = []
            for i, pick in enumerate(picks):
                img = cv2.imread(os.path.join(folder, names[pick]), cv2.IMREAD_GRAYSCALE)
                h_mat = random_homography(rng, f, c)
                gt, valid = exact_flow(h_mat, img.shape[1], img.shape[0])
                magnitudes.append(np.linalg.norm(gt, axis=2)[valid].mean())
                a, b, second = write_pair(img, h_mat, tmp, f"p{i}")
                for preset in ["fast", "medium", "accurate"]:
                    out = os.path.join(tmp, "f.flo")
                    r = subprocess.run([binary, "flow", a, b, "--out", out, "--preset", preset, "--repeat", "5"],
                                       check=True, capture_output=True, text=True)
                    ms = float(re.search(r"in ([0-9.]+) ms", r.stderr).group(1))
                    err = np.linalg.norm(read_flo(out) - gt, axis=2)[valid].mean()
                    rows.setdefault(f"openvo {preset}", []).append((err, ms))
                for name, preset in [("ULTRAFAST", cv2.DISOPTICAL_FLOW_PRESET_ULTRAFAST),
                                     ("FAST", cv2.DISOPTICAL_FLOW_PRESET_FAST),
                                     ("MEDIUM", cv2.DISOPTICAL_FLOW_PRESET_MEDIUM)]:
                    dis = cv2.DISOpticalFlow_create(preset)
                    dis.calc(img, second, None)  # warm-up
                    times = []
                    for _ in range(5):
                        t = time.perf_counter()
                        flow = dis.calc(img, second, None)
                        times.append((time.perf_counter() - t) * 1e3)
                    err = np.linalg.norm(flow - gt, axis=2)[valid].mean()
                    rows.setdefault(f"OpenCV DIS {name}", []).append((err, float(np.median(times))))
            print(f"{label}: {pairs} pairs, exact flow {np.mean(magnitudes):.1f} px on average")
            print()
            print("| method | mean EPE px | median time ms |")
            print("|---|---|---|")
            for name, v in rows.items():
                print(f"| {name} | {np.mean([x[0] for x in v]):.3f} | {np.median([x[1] for x in v]):.1f} |")
            print()


if __name__ == "__main__":
    main()
