#!/usr/bin/env python3
"""Optical flow, side by side in one run: openvo's presets (`openvo flow`) and OpenCV's DIS presets
(opencv-python-headless), end-point error against the exact ground-truth flow of synthetic
sequences (`openvo synth --flow`) and time per pair. Prints a markdown table.

Usage: benches/flow_vs_opencv.py OPENVO_BINARY [SEED ...]
Env OPENVO_FLOW_FPS (default 10): the frame rate of the pairs (2.5: flows of 100-200+ px).
Needs numpy and opencv-python-headless (pip install numpy opencv-python-headless).
"""
import os
import re
import subprocess
import sys
import tempfile
import time

import cv2
import numpy as np


def read_flo(path):
    with open(path, "rb") as f:
        assert f.read(4) == b"PIEH"
        w, h = np.frombuffer(f.read(8), dtype="<i4")
        return np.frombuffer(f.read(), dtype="<f4").reshape(h, w, 2)


def epe(est, gt):
    valid = np.isfinite(gt).all(axis=2)
    # Pixels whose ground-truth target stays inside the image.
    h, w = gt.shape[:2]
    ys, xs = np.mgrid[0:h, 0:w]
    tx, ty = xs + gt[..., 0], ys + gt[..., 1]
    valid &= (tx >= 0) & (tx <= w - 1) & (ty >= 0) & (ty <= h - 1)
    d = np.linalg.norm(est - gt, axis=2)[valid]
    return float(d.mean())


def main():
    binary = sys.argv[1]
    seeds = [int(s) for s in sys.argv[2:]] or [301, 302]
    fps = os.environ.get("OPENVO_FLOW_FPS", "10")
    cv2.setNumThreads(2)
    rows = {}
    with tempfile.TemporaryDirectory() as tmp:
        for seed in seeds:
            seq = os.path.join(tmp, f"s{seed}")
            subprocess.run([binary, "synth", "--out", seq, "--seed", str(seed), "--frames", "12", "--fps", fps, "--flow"],
                           check=True, capture_output=True)
            for k in range(0, 11, 2):
                a = os.path.join(seq, "image_0", f"{k:06}.png")
                b = os.path.join(seq, "image_0", f"{k + 1:06}.png")
                gt = read_flo(os.path.join(seq, "flow", f"{k:06}.flo"))
                for preset in ["fast", "medium", "accurate"]:
                    out = os.path.join(tmp, "f.flo")
                    r = subprocess.run([binary, "flow", a, b, "--out", out, "--preset", preset, "--repeat", "5"], check=True, capture_output=True, text=True)
                    ms = float(re.search(r"in ([0-9.]+) ms", r.stderr).group(1))
                    rows.setdefault(f"openvo {preset}", []).append((epe(read_flo(out), gt), ms))
                ia, ib = cv2.imread(a, cv2.IMREAD_GRAYSCALE), cv2.imread(b, cv2.IMREAD_GRAYSCALE)
                for name, preset in [("ULTRAFAST", cv2.DISOPTICAL_FLOW_PRESET_ULTRAFAST), ("FAST", cv2.DISOPTICAL_FLOW_PRESET_FAST),
                                     ("MEDIUM", cv2.DISOPTICAL_FLOW_PRESET_MEDIUM)]:
                    dis = cv2.DISOpticalFlow_create(preset)
                    dis.calc(ia, ib, None)  # warm-up
                    t = time.perf_counter()
                    f = dis.calc(ia, ib, None)
                    ms = (time.perf_counter() - t) * 1e3
                    rows.setdefault(f"OpenCV DIS {name}", []).append((epe(f, gt), ms))
    print("| method | mean EPE px | median time ms |")
    print("|---|---|---|")
    for name, v in rows.items():
        e = np.mean([x[0] for x in v])
        t = np.median([x[1] for x in v])
        print(f"| {name} | {e:.3f} | {t:.1f} |")


if __name__ == "__main__":
    main()
