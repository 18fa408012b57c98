#!/usr/bin/env python3
"""An independent implementation of the KITTI odometry devkit / XVO evaluation protocol, used to
produce the fixture values that `openvo eval` must reproduce (tests/eval_reference.rs).

It reads KITTI ground truth, perturbs it with a deterministic formula (the Rust test applies the
same formula), and evaluates with plain numpy, written from the devkit's C++ (evaluate_odometry.cpp)
and the XVO evaluator's description, not from openvo's code:
  - first-frame alignment of both trajectories, no other fit;
  - segments of 100..800 m every 10 frames, end = first frame with dist > dist[first] + len;
  - E = inv(inv(est_f) est_l) (inv(gt_f) gt_l); t_err = |t(E)|/len, r_err = angle(E)/len;
  - ATE = RMSE of aligned positions; s_err with eps 1e-4, gt steps <= 0.01 m skipped.

Perturbation of step k >= 1 (D_k = inv(gt_{k-1}) gt_k, 4x4):
  t' = (1 + a sin(0.01 k)) t(D_k) + [c sin(0.07 k), 0, 0];  R' = R(D_k) Ry(b cos(0.013 k));
  est_0 = gt_0, est_k = est_{k-1} [R' | t'].

Usage: kitti_devkit_reference.py GT_DIR OUT.json
"""
import json
import math
import os
import sys

import numpy as np

CASES = [
    {"seq": "03", "stride": 1, "a": 0.05, "b": 0.002, "c": 0.01},
    {"seq": "04", "stride": 1, "a": 0.10, "b": 0.0005, "c": 0.0},
    {"seq": "07", "stride": 1, "a": -0.03, "b": 0.001, "c": 0.02},
    {"seq": "05", "stride": 2, "a": 0.02, "b": -0.0015, "c": 0.005},
    {"seq": "06", "stride": 3, "a": 0.04, "b": 0.001, "c": 0.0},
]


def load(path):
    poses = []
    for line in open(path):
        v = [float(x) for x in line.split()]
        if len(v) != 12:
            continue
        m = np.eye(4)
        m[:3, :] = np.array(v).reshape(3, 4)
        poses.append(m)
    return poses


def perturb(gt, a, b, c):
    est = [gt[0].copy()]
    for k in range(1, len(gt)):
        d = np.linalg.inv(gt[k - 1]) @ gt[k]
        th = b * math.cos(0.013 * k)
        ry = np.array([[math.cos(th), 0, math.sin(th)], [0, 1, 0], [-math.sin(th), 0, math.cos(th)]])
        step = np.eye(4)
        step[:3, :3] = d[:3, :3] @ ry
        step[:3, 3] = (1 + a * math.sin(0.01 * k)) * d[:3, 3] + np.array([c * math.sin(0.07 * k), 0, 0])
        est.append(est[-1] @ step)
    return est


def rot_err(e):
    d = 0.5 * (e[0, 0] + e[1, 1] + e[2, 2] - 1.0)
    return math.acos(max(min(d, 1.0), -1.0))


def evaluate(gt, est):
    g0, e0 = np.linalg.inv(gt[0]), np.linalg.inv(est[0])
    gt = [g0 @ m for m in gt]
    est = [e0 @ m for m in est]
    dist = [0.0]
    for i in range(1, len(gt)):
        dist.append(dist[-1] + float(np.linalg.norm(gt[i][:3, 3] - gt[i - 1][:3, 3])))
    t_errs, r_errs = [], []
    for first in range(0, len(gt), 10):
        for length in [100, 200, 300, 400, 500, 600, 700, 800]:
            last = next((i for i in range(first, len(gt)) if dist[i] > dist[first] + length), None)
            if last is None:
                continue
            dg = np.linalg.inv(gt[first]) @ gt[last]
            de = np.linalg.inv(est[first]) @ est[last]
            e = np.linalg.inv(de) @ dg
            t_errs.append(float(np.linalg.norm(e[:3, 3])) / length)
            r_errs.append(rot_err(e) / length)
    pos = np.array([[*(g[:3, 3] - e[:3, 3])] for g, e in zip(gt, est)])
    ate = math.sqrt(float(np.mean(np.sum(pos ** 2, axis=1))))
    s = []
    for k in range(1, len(gt)):
        tg = float(np.linalg.norm((np.linalg.inv(gt[k - 1]) @ gt[k])[:3, 3]))
        tp = float(np.linalg.norm((np.linalg.inv(est[k - 1]) @ est[k])[:3, 3]))
        if tg <= 0.01:
            continue
        s.append(1 - min((tg + 1e-4) / (tp + 1e-4), (tp + 1e-4) / (tg + 1e-4)))
    return {
        "segments": len(t_errs),
        "t_err_percent": float(np.mean(t_errs)) * 100 if t_errs else None,
        "r_err_deg_per_100m": math.degrees(float(np.mean(r_errs))) * 100 if r_errs else None,
        "ate_m": ate,
        "s_err": float(np.mean(s)) if s else 0.0,
    }


def main():
    gt_dir, out = sys.argv[1], sys.argv[2]
    results = []
    for case in CASES:
        gt = load(os.path.join(gt_dir, case["seq"] + ".txt"))[:: case["stride"]]
        est = perturb(gt, case["a"], case["b"], case["c"])
        r = dict(case)
        r.update(evaluate(gt, est))
        results.append(r)
        print(r)
    with open(out, "w") as f:
        json.dump({"generator": "tests/reference/kitti_devkit_reference.py", "cases": results}, f, indent=1)


if __name__ == "__main__":
    main()
