#!/usr/bin/env python3
"""The kitchen's depth images, an independent baseline beside openvo: OpenCV's PnP (Shi-Tomasi
corners tracked by pyramidal Lucas-Kanade, back-projected on the 7-Scenes depth image at the
first frame, RANSAC PnP) on pairs k frames apart, against the ground truth and against openvo
run on the same frames (`--platform handheld --use-depth`, calibrated). Medians over the pairs
of the step's length ratio and its rotation angle's ratio (the pairs whose true step moved 1 cm,
and those whose true step turned 1 deg, a frame apart or more). Where the baseline and openvo
agree with each other but not with the ground truth, the disagreement is between the truth and
the images.

Usage: benches/rgbd_baseline.py OPENVO_BINARY
Needs numpy, scipy and opencv-python-headless.
"""
import os
import subprocess
import sys
import tempfile

import cv2
import numpy as np
from scipy.spatial.transform import Rotation

SCENES = os.path.join(os.path.dirname(__file__), "../../shared/data/7scenes/redkitchen_f0000-0598_15hz")


def camera(scenes):
    p = [float(v) for v in open(os.path.join(scenes, "calib.txt")).read().split()[1:13]]
    return np.array([[p[0], 0, p[2]], [0, p[5], p[6]], [0, 0, 1.0]])


def homogeneous(rotation, translation):
    m = np.eye(4)
    m[:3, :3] = rotation
    m[:3, 3] = translation
    return m


def pnp_step(scenes, k_matrix, a, b):
    """`camera_b_from_camera_a` by PnP on frame a's depth, or None."""
    first = cv2.imread(f"{scenes}/image_2/{a:06d}.jpg", cv2.IMREAD_GRAYSCALE)
    second = cv2.imread(f"{scenes}/image_2/{b:06d}.jpg", cv2.IMREAD_GRAYSCALE)
    depth = cv2.imread(f"{scenes}/depth/{a:06d}.png", cv2.IMREAD_UNCHANGED).astype(float) / 1000.0
    corners = cv2.goodFeaturesToTrack(first, 2000, 0.01, 7)
    tracked, status, _ = cv2.calcOpticalFlowPyrLK(first, second, corners, None, winSize=(21, 21), maxLevel=4)
    ok = status[:, 0] == 1
    p, q = corners[ok, 0], tracked[ok, 0]
    u = np.round(p).astype(int)
    h, w = depth.shape
    d = depth[u[:, 1].clip(0, h - 1), u[:, 0].clip(0, w - 1)]
    valid = (d > 0.3) & (d < 4.0)
    p, q, d = p[valid], q[valid], d[valid]
    if len(p) < 20:
        return None
    fx, fy, cx, cy = k_matrix[0, 0], k_matrix[1, 1], k_matrix[0, 2], k_matrix[1, 2]
    points = np.stack([(p[:, 0] - cx) / fx * d, (p[:, 1] - cy) / fy * d, d], axis=1)
    found, rvec, tvec, _ = cv2.solvePnPRansac(points, q, k_matrix, None, reprojectionError=1.5, iterationsCount=300)
    if not found:
        return None
    return homogeneous(cv2.Rodrigues(rvec)[0], tvec[:, 0])


def main():
    binary = sys.argv[1]
    scenes = os.path.abspath(SCENES)
    k_matrix = camera(scenes)
    truth = [homogeneous(m[:, :3], m[:, 3]) for m in np.loadtxt(f"{scenes}/poses.txt").reshape(-1, 3, 4)]
    with tempfile.TemporaryDirectory() as tmp:
        tum = os.path.join(tmp, "openvo.tum")
        subprocess.run(
            [binary, "run", scenes, "--platform", "handheld", "--use-depth", "--calib", f"{scenes}/calib.txt",
             "--tum", tum],
            check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        )
        rows = np.loadtxt(tum)
    estimate = [homogeneous(Rotation.from_quat(r[4:8]).as_matrix(), r[1:4]) for r in rows]
    print("median ratio over the pairs: the step's length / the step's rotation angle")
    print()
    print("| frames apart | pairs | OpenCV PnP / truth | openvo / truth | openvo / OpenCV PnP |")
    print("|---|---|---|---|---|")
    for k in (1, 3, 6):
        lengths, turns = [], []
        for a in range(0, len(estimate) - k, 3):
            b = a + k
            baseline = pnp_step(scenes, k_matrix, a, b)
            if baseline is None:
                continue
            true_step = np.linalg.inv(truth[b]) @ truth[a]
            ours = np.linalg.inv(estimate[b]) @ estimate[a]
            size = lambda m: (np.linalg.norm(m[:3, 3]), np.linalg.norm(Rotation.from_matrix(m[:3, :3]).as_rotvec()))
            (tl, tr), (pl, pr), (ol, orr) = size(true_step), size(baseline), size(ours)
            if tl > 0.01 * k:
                lengths.append((pl / tl, ol / tl, ol / pl))
            if tr > np.radians(1.0) * k:
                turns.append((pr / tr, orr / tr, orr / pr))
        median = lambda ratios: np.median(ratios, axis=0) if ratios else [float("nan")] * 3
        cells = " | ".join(f"{x:.3f} / {y:.3f}" for x, y in zip(median(lengths), median(turns)))
        print(f"| {k} | {len(lengths)} / {len(turns)} | {cells} |")


if __name__ == "__main__":
    main()
