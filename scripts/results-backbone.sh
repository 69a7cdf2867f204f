#!/usr/bin/env bash
# The committed command behind docs/results-pretrained.* and docs/results-gt-noisy.*: the evaluation of
# scripts/results.sh (five methods, camera sweep; no ablation or other rigs) with another backbone in place of the
# SimpleBaseline trained here, and a weight net trained on that backbone's cached heatmaps.
#
#   scripts/results-backbone.sh pretrained:full   # MediaPipe BlazePose full, never trained on our data
#                                                 # (needs `adafuse models fetch`) -> docs/results-pretrained.*
#   scripts/results-backbone.sh gt-noisy          # the pseudo-backbone: Gaussians at the true 2D joints, occluded
#                                                 # joints displaced and weakened; a diagnostic of the fusion in
#                                                 # the paper's regime, not a network -> docs/results-gt-noisy.*
#
# Needs the default dataset: adafuse generate --out runs/data/op-default --frames 2000 --seed 0 --size 256
# Every step resumes.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
PY="${PYTHON:-$ROOT/.venv/bin/python}"
SPEC="${1:?usage: scripts/results-backbone.sh pretrained:full|gt-noisy}"
case "$SPEC" in
  pretrained*) TAG=pretrained ;;
  gt-noisy) TAG=gt-noisy ;;
  *) echo "results-backbone.sh: unknown backbone $SPEC (pretrained[:VARIANT] or gt-noisy)" >&2; exit 2 ;;
esac
export OMP_WAIT_POLICY=PASSIVE
mkdir -p runs/exp
cfg="runs/exp/fusion-$TAG.toml"
sed -e "s#^backbone = .*#backbone = \"$SPEC\"#" -e "s#^out = .*#out = \"runs/exp/fusion-$TAG\"#" \
  configs/experiment/fusion-full.toml > "$cfg"
"$PY" -m adafuse.cli train fusion --config "$cfg" --resume --quiet
"$PY" -m adafuse.cli evaluate --data runs/data/op-default --backbone "$SPEC" \
  --fusion "runs/exp/fusion-$TAG/weight_net.pt" \
  --cache runs/exp/cache --out "runs/exp/eval-$TAG" --json "runs/exp/results-$TAG.json" --quiet
mkdir -p "docs/results-$TAG"
sed -E "s#\]\(([a-z_]+\.png)\)#](results-$TAG/\1)#" "runs/exp/eval-$TAG/report.md" > "docs/results-$TAG.md"
cp "runs/exp/results-$TAG.json" "docs/results-$TAG.json"
cp "runs/exp/eval-$TAG"/*.png "docs/results-$TAG/" 2>/dev/null || true
echo "results: docs/results-$TAG.md"
