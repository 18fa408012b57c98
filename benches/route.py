"""A recorded route for the benches: KITTI camera poses at 10 Hz from driving phases.

Usage: route.py PHASES OUT, PHASES "seconds,speed_from,speed_to,curvature;..." (m/s, 1/m; a
negative speed backs up).
"""
import math
import sys

dt, x, z, heading = 0.1, 0.0, 0.0, 0.0


def pose():
    c, s = math.cos(heading), math.sin(heading)
    return " ".join("%.9e" % v for v in [c, 0, s, x, 0, 1, 0, 0, -s, 0, c, z])


rows = [pose()]
for phase in sys.argv[1].split(";"):
    seconds, v0, v1, curvature = map(float, phase.split(","))
    n = int(round(seconds / dt))
    for i in range(n):
        v = v0 + (v1 - v0) * (i + 0.5) / n
        heading += v * curvature * dt
        x += v * dt * math.sin(heading)
        z += v * dt * math.cos(heading)
        rows.append(pose())
open(sys.argv[2], "w").write("\n".join(rows) + "\n")
