#!/usr/bin/env bash
# The 64 x 64 heatmap CPU backbone (issue 16), stage by stage; every step resumes after an interruption.
#   scripts/train-backbone-hr64.sh            # data (if missing), then the next stage: stage 2 from the committed
#                                             # stage-1 weights (src/adafuse/assets/backbone-hr64/model.pt)
#   scripts/train-backbone-hr64.sh --stage 1  # stage 1 from the shipped 128 px backbone instead (what made them)
#   scripts/train-backbone-hr64.sh --eval     # also evaluate the stage's model.pt on the full validation split
# Runs single-threaded (OMP_NUM_THREADS=1, the configs' threads = 1): set THREADS=N to use more cores.
# Outputs: runs/data/op-marks, runs/backbone-hr64-stage{1,2}/ (model.pt, last.pt, log.csv, metrics.json),
# runs/backbone-eval/hr64-stageN-val.json.
set -euo pipefail
STAGE=2
EVAL=0
while [[ $# -gt 0 ]]; do
  case "$1" in
    --stage) STAGE="$2"; shift ;;
    --eval) EVAL=1 ;;
    -h|--help) sed -n '2,/^set -euo/p' "$0" | sed '$d'; exit 0 ;;
    *) echo "train-backbone-hr64.sh: unknown argument $1 (see --help)" >&2; exit 2 ;;
  esac
  shift
done
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
PY="${PYTHON:-}"
if [[ -z "$PY" ]]; then
  if [[ -x "$ROOT/.venv/bin/python" ]]; then PY="$ROOT/.venv/bin/python"; else PY=python3; fi
fi
export OMP_NUM_THREADS="${THREADS:-1}"
ADAFUSE=("$PY" -m adafuse.cli)
CONFIG="configs/backbone-hr64-stage$STAGE.toml"
[[ -f "$CONFIG" ]] || { echo "train-backbone-hr64.sh: no $CONFIG" >&2; exit 2; }
RUN="runs/backbone-hr64-stage$STAGE"

"${ADAFUSE[@]}" generate --out runs/data/op-marks --frames 2000 --seed 0 --size 256 --no-progress
RESUME=()
[[ -f "$RUN/last.pt" ]] && RESUME=(--resume)
"${ADAFUSE[@]}" train backbone --config "$CONFIG" --run-dir "$RUN" --no-progress "${RESUME[@]}"
if [[ $EVAL == 1 ]]; then
  mkdir -p runs/backbone-eval
  "${ADAFUSE[@]}" models evaluate --backbone "$RUN/model.pt" --data runs/data/op-marks --split val \
    --threads "$OMP_NUM_THREADS" --out "runs/backbone-eval/hr64-stage$STAGE-val.json"
fi
