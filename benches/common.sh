# Shared by the bench scripts, sourced from the repository root with BIN set: builds BIN when it
# is missing, makes TMP (removed on exit), names the shared real clips (KITTI, SCENES) and defines
# `metric KEY...`, which prints those keys of
# the `openvo run` JSON report on stdin as a markdown row's cells (3 decimals, integers as they
# are, n/a for none).
[ -x "$BIN" ] || cargo build --release
TMP=$(mktemp -d)
trap 'rm -rf "$TMP"' EXIT
# The real clips in ../shared/data (read from there only): the KITTI 06 clip and the 7-Scenes
# RedKitchen stretch.
KITTI=../shared/data/kitti/06_f0000-0050
SCENES=../shared/data/7scenes/redkitchen_f0000-0598_15hz

metric() {
  python3 -c "import json,sys; d=json.load(sys.stdin); print(' | '.join('n/a' if d[k] is None else (str(d[k]) if isinstance(d[k], int) else f'{d[k]:.3f}') for k in sys.argv[1:]))" "$@"
}

# `summary` prints the `openvo run` JSON report on stdin as one cell: t_err % / r_err deg/100m /
# ATE m / s_err (n/a where undefined: paths shorter than 100 m have no t_err or r_err).
summary() {
  python3 -c "import json,sys; d=json.load(sys.stdin); f=lambda k, p: 'n/a' if d[k] is None else f'{d[k]:.{p}f}'; print(f\"{f('t_err_percent', 2)} / {f('r_err_deg_per_100m', 2)} / {f('ate_m', 2)} / {f('s_err', 3)}\")"
}

# `held_out_rows FPS...`: the held-out synthetic drives (seeds 101 and 102, 30 s, FoV 60 and 90
# deg) at each rate, each rendered into $TMP/s and handed to the calling script's own
# `row DIR LABEL ARGS...` with the FoV given and the drive's ground truth.
held_out_rows() {
  local seed fps hfov
  for seed in 101 102; do
    for fps in "$@"; do
      for hfov in 60 90; do
        "$BIN" synth --out "$TMP/s" --seed "$seed" --fps "$fps" --frames "$(python3 -c "print(int(30*$fps))")" \
          --hfov "$hfov" 2>/dev/null
        row "$TMP/s" "synthetic seed $seed, $hfov deg | $fps Hz | hfov given" --hfov "$hfov" --gt "$TMP/s/poses.txt"
        rm -rf "$TMP/s"
      done
    done
  done
}
