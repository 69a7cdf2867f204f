#!/usr/bin/env bash
# The committed command behind docs/results-pretrained.{md,json}: the same evaluation as scripts/results.sh with
# the pretrained real-image backbone (MediaPipe BlazePose full, never trained on our data) in place of the
# SimpleBaseline trained here: a weight net trained on its cached heatmaps, then the five methods and the camera
# sweep (no ablation or other rigs).
#
#   scripts/results-pretrained.sh
#
# Needs `adafuse models fetch` (the BlazePose model) and the default dataset:
#   adafuse generate --out runs/data/op-default --frames 2000 --seed 0 --size 256
# Every step resumes. Outputs: runs/exp/eval-pretrained/*, copied to docs/results-pretrained.md and
# docs/results-pretrained/.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
PY="${PYTHON:-$ROOT/.venv/bin/python}"
export OMP_WAIT_POLICY=PASSIVE
mkdir -p runs/exp
"$PY" -m adafuse.cli train fusion --config configs/experiment/fusion-pretrained.toml --resume --quiet
"$PY" -m adafuse.cli evaluate --data runs/data/op-default --backbone pretrained:full \
  --fusion runs/exp/fusion-pretrained/weight_net.pt \
  --cache runs/exp/cache --out runs/exp/eval-pretrained --json runs/exp/results-pretrained.json --quiet
mkdir -p docs/results-pretrained
sed -E 's#\]\(([a-z_]+\.png)\)#](results-pretrained/\1)#' runs/exp/eval-pretrained/report.md > docs/results-pretrained.md
cp runs/exp/results-pretrained.json docs/results-pretrained.json
cp runs/exp/eval-pretrained/*.png docs/results-pretrained/ 2>/dev/null || true
echo "results: docs/results-pretrained.md"
