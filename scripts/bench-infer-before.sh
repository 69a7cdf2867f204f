#!/usr/bin/env bash
# adafuse infer before the engine (milestone 1, commit 4f8002e) against this checkout, in one run, on the
# recording of `adafuse bench infer` (6 cameras of mixed sizes, BODY_25B, 300 frames, OpenPose JSON):
# whole-process wall and CPU seconds of `adafuse infer --keypoints` per method, THREADS torch threads (default 1).
# The code before reconstructed the paper's 15 joints only; now every input keypoint (25) by default, so both
# are timed.
#
#   scripts/bench-infer-before.sh [WORKDIR]      (needs git history: a clone, not an archive)
#
# Timings on a shared machine mean something only as the ratio of the two lines of one method.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
PY="${PYTHON:-$ROOT/.venv/bin/python}"
WORK="${1:-$(mktemp -d)}"
mkdir -p "$WORK"
[ -d "$WORK/m1" ] || git -C "$ROOT" worktree add -f --detach "$WORK/m1" 4f8002e -q
[ -f "$WORK/rec/calib.toml" ] || PYTHONPATH="$ROOT/src" "$PY" -c \
  "from pathlib import Path; from adafuse.bench.infer import make_recording; make_recording(Path('$WORK/rec'))"
run() {  # SRC METHOD LABEL [EXTRA ARGS]
  rm -rf "$WORK/out"
  /usr/bin/time -f "$3 $2: wall %e s, cpu %U + %S s" env OMP_NUM_THREADS="${THREADS:-1}" PYTHONPATH="$1" "$PY" -c \
    "import sys; from adafuse.cli import main; sys.exit(main(sys.argv[1:]))" infer --calib "$WORK/rec/calib.toml" \
    --keypoints "$WORK/rec/pose" --out "$WORK/out" --method "$2" --fps 30 --overlays 0 --no-plot --quiet "${@:4}" \
    > /dev/null 2> "$WORK/err.txt" || { tail -3 "$WORK/err.txt"; exit 1; }
  tail -1 "$WORK/err.txt"
}
for m in adafuse ransac; do
  run "$WORK/m1/src" "$m" "before (4f8002e)"
  run "$ROOT/src" "$m" "now (all 25 keypoints)"
  run "$ROOT/src" "$m" "now (--joints occlusion_person: the 15 joints the code before could reconstruct)" --joints occlusion_person
done
