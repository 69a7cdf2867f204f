#!/usr/bin/env bash
# The 64 x 64 heatmap CPU backbone (issue 16), stage by stage; every step resumes after an interruption (generate
# continues a partial dataset, training continues from the run's last.pt, written atomically after every epoch).
#   scripts/train-backbone-hr64.sh --stage 1 --eval  # data (if missing), stage 1 from the shipped 128 px backbone,
#                                                   # then its model.pt on the full validation split
#   scripts/train-backbone-hr64.sh                   # stage 2 from the committed stage-1 weights
#                                                   # (src/adafuse/assets/backbone-hr64/model.pt)
# Single-threaded (OMP_NUM_THREADS=1, the configs' threads = 1): set THREADS=N to use more cores.
# RUNS=DIR puts data and runs under DIR instead of runs/ (the dataset is DIR/data/op-marks, the runs
# DIR/backbone-hr64-stage{1,2}/ with model.pt, last.pt, log.csv, metrics.json; the evaluation
# DIR/backbone-eval/hr64-stageN-val.json).
# In the background on a shared machine (what made stage 1; see docs/backbone.md):
#   mkdir -p /work/scratch/backbone && RUNS=/work/scratch/backbone nohup nice -n 19 \
#     scripts/train-backbone-hr64.sh --stage 1 --eval >> /work/scratch/backbone/stage1.log 2>&1 &
# Measured cost on this CPU (one core, Xeon with AVX-512): generating the 2000 frames ~0.2 CPU-s a frame;
# a training step (2 frames x 8 views = 16 crops) 1.25 CPU-s; validation of 40 frames 8 CPU-s: stage 1
# (56 epochs x 60 steps) about 80 CPU-minutes, stage 2 (30 epochs) about 42.
set -euo pipefail
STAGE=2
EVAL=0
while [[ $# -gt 0 ]]; do
  case "$1" in
    --stage) STAGE="${2:?--stage needs 1 or 2}"; shift ;;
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
export PYTHONPATH="$ROOT/src${PYTHONPATH:+:$PYTHONPATH}"
RUNS="${RUNS:-runs}"
ADAFUSE=("$PY" -m adafuse)
CONFIG="configs/backbone-hr64-stage$STAGE.toml"
[[ -f "$CONFIG" ]] || { echo "train-backbone-hr64.sh: no $CONFIG" >&2; exit 2; }
INIT="$(sed -n 's/^init = "\(.*\)"$/\1/p' "$CONFIG")"
if [[ -n "$INIT" && ! -f "$INIT" && ! -f "$RUNS/backbone-hr64-stage$STAGE/last.pt" ]]; then
  echo "train-backbone-hr64.sh: stage $STAGE starts from $INIT, which is missing: train and commit the previous stage first" >&2
  exit 2
fi
DATA="$RUNS/data/op-marks"
RUN="$RUNS/backbone-hr64-stage$STAGE"

echo "$(date -u +%FT%TZ) stage $STAGE: data $DATA, run $RUN, $OMP_NUM_THREADS thread(s), pid $$"
"${ADAFUSE[@]}" generate --out "$DATA" --frames 2000 --seed 0 --size 256 --no-progress
echo "$(date -u +%FT%TZ) data ready"
RESUME=()
[[ -f "$RUN/last.pt" ]] && RESUME=(--resume)
"${ADAFUSE[@]}" train backbone --config "$CONFIG" --run-dir "$RUN" --data-root "$DATA" --no-progress "${RESUME[@]}"
echo "$(date -u +%FT%TZ) stage $STAGE trained: $RUN/model.pt"
if [[ $EVAL == 1 ]]; then
  mkdir -p "$RUNS/backbone-eval"
  "${ADAFUSE[@]}" models evaluate --backbone "$RUN/model.pt" --data "$DATA" --split val \
    --threads "$OMP_NUM_THREADS" --out "$RUNS/backbone-eval/hr64-stage$STAGE-val.json"
  echo "$(date -u +%FT%TZ) evaluated: $RUNS/backbone-eval/hr64-stage$STAGE-val.json"
fi
