#!/usr/bin/env bash
# The committed command behind docs/results.{md,json}: train the weight nets on the cached heatmaps of a
# trained backbone, then run the whole evaluation (five methods, camera sweep, ablation, generalisation).
#
#   scripts/results.sh [BACKBONE_CKPT]     (default: the shipped src/adafuse/assets/backbone-cpu/model.pt)
#
# Needs the datasets (same seeds as scripts/reproduce.sh):
#   adafuse generate --out runs/data/op-default --frames 2000 --seed 0 --size 256
#   adafuse generate --out runs/data/ring4 --frames 400 --seed 1 --rig ring4
#   adafuse generate --out runs/data/ring6 --frames 400 --seed 1 --rig ring6
# Every step resumes. Outputs: runs/exp/eval/{report.md,results.json,*.png}, copied to docs/results.* and docs/results/.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
PY="${PYTHON:-$ROOT/.venv/bin/python}"
BACKBONE="${1:-src/adafuse/assets/backbone-cpu/model.pt}"
export OMP_WAIT_POLICY=PASSIVE
for name in full appearance geometry ring4 ring6; do
  cfg="runs/exp/fusion-$name.toml"
  mkdir -p runs/exp
  sed "s#^backbone = .*#backbone = \"$BACKBONE\"#" "configs/experiment/fusion-$name.toml" > "$cfg"
  "$PY" -m adafuse.cli train fusion --config "$cfg" --resume --quiet
done
"$PY" -m adafuse.cli evaluate --data runs/data/op-default --backbone "$BACKBONE" \
  --fusion runs/exp/fusion-full/weight_net.pt \
  --fusion-appearance runs/exp/fusion-appearance/weight_net.pt --fusion-geometry runs/exp/fusion-geometry/weight_net.pt \
  --rig ring4=runs/data/ring4,runs/exp/fusion-ring4/weight_net.pt \
  --rig ring6=runs/data/ring6,runs/exp/fusion-ring6/weight_net.pt \
  --cache runs/exp/cache --out runs/exp/eval --json runs/exp/results.json --quiet
mkdir -p docs/results
sed -E 's#\]\(([a-z_]+\.png)\)#](results/\1)#' runs/exp/eval/report.md > docs/results.md
cp runs/exp/results.json docs/results.json
cp runs/exp/eval/*.png docs/results/ 2>/dev/null || true
echo "results: docs/results.md"
