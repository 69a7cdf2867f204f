#!/usr/bin/env bash
# The committed command behind docs/results.{md,json}: train the weight nets on the cached heatmaps of a
# trained backbone, then run the whole evaluation (five methods, camera sweep, ablation, generalisation).
#
#   scripts/results.sh [--flip-test | --min-views K] [BACKBONE_CKPT]
#                                            (default backbone: the shipped src/adafuse/assets/backbone-cpu/model.pt)
#
# --flip-test: the backbone's heatmaps with its test-time flip (`[cache] flip_test = true`), weight nets trained on
# them; outputs under runs/exp-flip/ and docs/results-flip.* instead.
# --min-views K: weight nets trained on random subsets of K..8 views per batch (`min_views = K`); outputs under
# runs/exp-viewsK/ and docs/results-viewsK.*.
# Needs the datasets (same seeds as scripts/reproduce.sh):
#   adafuse generate --out runs/data/op-default --frames 2000 --seed 0 --size 256 --config configs/render-legacy.toml
#   adafuse generate --out runs/data/ring4 --frames 400 --seed 1 --rig ring4 --config configs/render-legacy.toml
#   adafuse generate --out runs/data/ring6 --frames 400 --seed 1 --rig ring6 --config configs/render-legacy.toml
# Every step resumes. Outputs: runs/exp/eval/{report.md,results.json,*.png}, copied to docs/results.* and docs/results/.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
PY="${PYTHON:-$ROOT/.venv/bin/python}"
EXP=runs/exp; DOC=docs/results; FLIP=false; MIN_VIEWS=0
case "${1:-}" in
  --flip-test) EXP=runs/exp-flip; DOC=docs/results-flip; FLIP=true; shift ;;
  --min-views) MIN_VIEWS="${2:?--min-views needs a number}"; EXP="runs/exp-views$MIN_VIEWS"
               DOC="docs/results-views$MIN_VIEWS"; shift 2 ;;
esac
BACKBONE="${1:-src/adafuse/assets/backbone-cpu/model.pt}"
export OMP_WAIT_POLICY=PASSIVE
mkdir -p "$EXP"
printf '[cache]\nflip_test = %s\n' "$FLIP" > "$EXP/eval.toml"
for name in full appearance geometry ring4 ring6; do
  cfg="$EXP/fusion-$name.toml"
  sed -e "s#^backbone = .*#backbone = \"$BACKBONE\"#" -e "s#^out = \"runs/exp/#out = \"$EXP/#" \
    -e "s#^\\[cache\\]#[cache]\\nflip_test = $FLIP#" -e "s#^min_visible_views = \\(.*\\)#&\\nmin_views = $MIN_VIEWS#" \
    "configs/experiment/fusion-$name.toml" > "$cfg"
  "$PY" -m adafuse.cli train fusion --config "$cfg" --resume --quiet
done
"$PY" -m adafuse.cli evaluate --data runs/data/op-default --backbone "$BACKBONE" \
  --fusion "$EXP/fusion-full/weight_net.pt" \
  --fusion-appearance "$EXP/fusion-appearance/weight_net.pt" --fusion-geometry "$EXP/fusion-geometry/weight_net.pt" \
  --rig "ring4=runs/data/ring4,$EXP/fusion-ring4/weight_net.pt" \
  --rig "ring6=runs/data/ring6,$EXP/fusion-ring6/weight_net.pt" \
  --config "$EXP/eval.toml" --cache runs/exp/cache --out "$EXP/eval" --json "$EXP/results.json" --quiet
mkdir -p "$DOC"
sed -E "s#\\]\\(([a-z_]+\\.png)\\)#]($(basename "$DOC")/\\1)#" "$EXP/eval/report.md" > "$DOC.md"
cp "$EXP/results.json" "$DOC.json"
cp "$EXP"/eval/*.png "$DOC/" 2>/dev/null || true
echo "results: $DOC.md"
