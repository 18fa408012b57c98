#!/usr/bin/env python3
"""Rotation gain per camera axis: how much of the true rotation an estimate reads. Over every span
of SPAN frames, the rotation vector of the estimated relative rotation against the ground truth's,
each camera axis (x right, y down, z the optical axis) fitted by least squares through the origin:
1.00 is exact; below 1 the estimate turns less than the truth says. A wrong focal length scales
the rotations about x and y (read from the image's shift) and leaves the roll about z alone.

Usage:
  benches/rotation_gain.py trajectory GT TUM_TRAJECTORY     (an `openvo run --tum` output)
  benches/rotation_gain.py opencv GT FOLDER FX              (OpenCV's five-point essential matrix
                                                             on FOLDER's images: independent)
GT: KITTI layout, a row per frame. Prints the three gains as `x / y / z` (n/a: an axis the truth
hardly turns about).
Needs numpy (and opencv-python-headless for `opencv`).
"""
import glob
import os
import sys

import numpy as np

SPAN = 5


def log_rotation(r):
    angle = np.arccos(np.clip((np.trace(r) - 1) / 2, -1, 1))
    if angle < 1e-9:
        return np.zeros(3)
    return angle / (2 * np.sin(angle)) * np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])


def quaternion_matrix(x, y, z, w):
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


# An axis the truth turns about by less than this RMS over a span, radians, has no gain (n/a).
LEAST_RMS_RAD = np.radians(0.1)


def gains(estimated, truth):
    """Per-axis least-squares slope of the estimated rotation vectors on the true ones (None
    for an axis the truth hardly turns about)."""
    e, t = np.array(estimated), np.array(truth)
    return [
        (e[:, a] @ t[:, a]) / (t[:, a] @ t[:, a]) if np.sqrt((t[:, a] ** 2).mean()) >= LEAST_RMS_RAD else None
        for a in range(3)
    ]


def of_trajectory(gt, tum_path):
    rows = np.loadtxt(tum_path)
    rotations = [quaternion_matrix(*row[4:8]) for row in rows]
    n = min(len(rotations), len(gt))
    spans = range(0, n - SPAN)
    estimated = [log_rotation(rotations[i].T @ rotations[i + SPAN]) for i in spans]
    truth = [log_rotation(gt[i].T @ gt[i + SPAN]) for i in spans]
    return gains(estimated, truth)


def of_opencv(gt, folder, fx):
    import cv2

    images = sorted(glob.glob(os.path.join(folder, "image_*", "*.*")))
    first = cv2.imread(images[0], cv2.IMREAD_GRAYSCALE)
    h, w = first.shape
    k = np.array([[fx, 0, w / 2], [0, fx, h / 2], [0, 0, 1.0]])
    estimated, truth = [], []
    for i in range(0, min(len(images), len(gt)) - SPAN, 3):
        a = cv2.imread(images[i], cv2.IMREAD_GRAYSCALE)
        b = cv2.imread(images[i + SPAN], cv2.IMREAD_GRAYSCALE)
        corners = cv2.goodFeaturesToTrack(a, 1500, 0.01, 7)
        moved, status, _ = cv2.calcOpticalFlowPyrLK(a, b, corners, None, winSize=(21, 21), maxLevel=4)
        kept = status[:, 0] == 1
        p, q = corners[kept], moved[kept]
        e, inliers = cv2.findEssentialMat(p, q, k, cv2.RANSAC, 0.999, 1.0)
        if e is None or e.shape != (3, 3):
            continue
        _, r, _, _ = cv2.recoverPose(e, p, q, k, mask=inliers)
        # recoverPose's R takes the first camera's points into the second's: first_from_second = Rᵀ.
        estimated.append(log_rotation(r.T))
        truth.append(log_rotation(gt[i].T @ gt[i + SPAN]))
    return gains(estimated, truth)


def main():
    mode, gt_path = sys.argv[1], sys.argv[2]
    gt = np.loadtxt(gt_path).reshape(-1, 3, 4)[:, :, :3]
    if mode == "trajectory":
        g = of_trajectory(gt, sys.argv[3])
    elif mode == "opencv":
        g = of_opencv(gt, sys.argv[3], float(sys.argv[4]))
    else:
        sys.exit(f"unknown mode {mode}")
    print(" / ".join("n/a" if v is None else f"{v:.2f}" for v in g))


if __name__ == "__main__":
    main()
