#!/usr/bin/env bash
# Focal-length self-calibration (`openvo intrinsics`) on synthetic cameras with a random
# horizontal FoV of 40-120 deg and a pitch of -3..3 deg (not given to the search), driving the first 15 s of real KITTI
# routes (../shared/data/kitti/gt_poses) at 10 Hz and the same drives at 20 Hz (a dashcam's
# rate), 640x384; and on the real KITTI 06 clip. Prints one markdown row per case and rate and a
# summary per rate: median and worst focal-length error of the estimates marked reliable, and how
# many were. Then `openvo run` without intrinsics on 45 s of
# KITTI route 06 (60 deg camera), which drives straight for 27 s, longer than the 15 s the
# self-calibration takes first: the turn after them gives the focal length; beside it the same
# drive with its FoV given.
# Usage: benches/intrinsics.sh [CASES] [OPENVO_BINARY]
set -euo pipefail
cd "$(dirname "$0")/.."
CASES=${1:-12}
BIN=${2:-target/release/openvo}
. benches/common.sh
ROUTES=../shared/data/kitti/gt_poses

echo "| case | Hz | route | true FoV deg | estimated FoV deg | fx error % | reported 1σ % | turning pairs | frames used | reliable | s |"
echo "|---|---|---|---|---|---|---|---|---|---|---|"
for hz in 10 20; do
  : >"$TMP/errors.$hz"
  for c in $(seq 1 "$CASES"); do
    route=$(printf '%02d' $(( (c - 1) % 11 )))
    read -r fov pitch < <(python3 -c "import random; r=random.Random($c); print(f'{r.uniform(40,120):.1f} {r.uniform(-3,3):.2f}')")
    "$BIN" synth --out "$TMP/s" --seed "$((500 + c))" --fps "$hz" --frames "$((15 * hz))" --hfov "$fov" \
      --camera-pitch-deg="$pitch" --route "$ROUTES/$route.txt" 2>/dev/null
    out=$("$BIN" intrinsics "$TMP/s")  # the search starts level: the pitch is not given
    python3 - "$c" "$hz" "$route" "$fov" "$out" "$TMP/errors.$hz" <<'EOF'
import json, math, sys
c, hz, route, fov, out, errors = sys.argv[1], sys.argv[2], sys.argv[3], float(sys.argv[4]), json.loads(sys.argv[5]), sys.argv[6]
f_true = 320 / math.tan(math.radians(fov) / 2)
if out["fx"] is None:
    print(f"| {c} | {hz} | {route} | {fov:.1f} | none | n/a | n/a | 0 | {out['frames']} | no | {out['seconds']:.1f} |")
    sys.exit()
err = 100 * (out["fx"] / f_true - 1)
sigma = "inf" if out["relative_sigma"] is None else f"{100 * out['relative_sigma']:.1f}"
print(f"| {c} | {hz} | {route} | {fov:.1f} | {out['hfov_deg']:.1f} | {err:+.1f} | {sigma} | {out['pairs']} | {out['frames']} | {'yes' if out['reliable'] else 'no'} | {out['seconds']:.1f} |")
if out["reliable"]:
    open(errors, "a").write(f"{abs(err)} {abs(err) / (100 * out['relative_sigma'])}\n")
EOF
    rm -rf "$TMP/s"
  done
done
echo
for hz in 10 20; do
  python3 - "$TMP/errors.$hz" "$CASES" "$hz" <<'EOF'
import sys, statistics
rows = [[float(x) for x in l.split()] for l in open(sys.argv[1]) if l.strip()]
n, hz = int(sys.argv[2]), sys.argv[3]
if rows:
    e, z = [r[0] for r in rows], [r[1] for r in rows]
    print(f"{hz} Hz: reliable {len(e)}/{n}: median |fx error| {statistics.median(e):.1f} %, worst {max(e):.1f} %; "
          f"median |error| / reported 1σ {statistics.median(z):.2f} (calibrated: 0.67)")
else:
    print(f"{hz} Hz: reliable 0/{n}")
EOF
done
if [ -d "$KITTI" ]; then
  for stride in 1 2 3; do
    echo "KITTI 06 clip (real, true fx 707.1 px, 82.6 deg), stride $stride: $("$BIN" intrinsics "$KITTI" --stride "$stride" | tr -d '\n ')"
  done
fi
echo
"$BIN" synth --out "$TMP/late" --seed 601 --fps 10 --frames 450 --hfov 60 --route "$ROUTES/06.txt" 2>/dev/null
echo "KITTI route 06, first 45 s (turning from 27 s on), synthetic 60 deg camera, 10 Hz:"
echo
echo "| intrinsics | focal length used | t_err % | r_err deg/100m | ATE m | inside 3 sigma |"
echo "|---|---|---|---|---|---|"
for given in none hfov; do
  args=(--gt "$TMP/late/poses.txt")
  [ "$given" = none ] || args+=(--hfov 60)
  out=$("$BIN" run "$TMP/late" "${args[@]}" 2>"$TMP/err")
  used=$(grep -oE '^intrinsics: .*' "$TMP/err" | sed 's/^intrinsics: //' || true)
  [ "$given" = none ] || used="given"
  echo "| $([ "$given" = none ] && echo none || echo "60 deg FoV given") | ${used:-n/a} | $(echo "$out" | python3 -c "import json,sys; d=json.load(sys.stdin); print(f\"{d['t_err_percent']:.2f} | {d['r_err_deg_per_100m']:.2f} | {d['ate_m']:.2f} | {100*d['within_3_sigma']:.0f} %\")") |"
done
