#!/usr/bin/env bash
# Reproduce the evaluation report from nothing, in one command:
#   generate data -> train the backbone -> train the fusion weight nets -> evaluate.
#
#   scripts/reproduce.sh                 # CPU-sized default: the shipped backbone's recipe (60 epochs in four
#                                        # stages) and weight nets; 2 h 15 min end to end on the 2-core
#                                        # machine (14 Dec 2026, mostly idle): data 4.5 min, backbone 2 h 5 min
#                                        # (60 x ~2 min), heatmap caches + five weight nets + evaluation 6 min
#   scripts/reproduce.sh --quick         # the same pipeline, tiny: capsule bodies, few frames and steps; a
#                                        # machinery check, its figures mean nothing (2 min 7 s on the 2-core
#                                        # machine beside a training job, 14 Dec 2026)
#   scripts/reproduce.sh --quick --backbone gt-noisy   # pseudo-backbone, no backbone training: ~2 min
#                                        # (machinery check only; results labelled as such)
#   scripts/reproduce.sh --out DIR --workers K --threads T
#
# Every step resumes: re-running the command after an interruption continues where it stopped (the generator
# skips finished frames, the trainers resume from last.pt, heatmap caches keep finished shards).
# Outputs: DIR/eval/report.md, DIR/eval/results.json (+ PNGs), DIR/results.json; the shipped weight net is
# DIR/fusion/full/weight_net.pt. Copy the default run's results to docs/results.{json,md} to publish them.
set -euo pipefail

QUICK=0
OUT=""
BACKBONE=""
WORKERS=2
THREADS=2
while [[ $# -gt 0 ]]; do
  case "$1" in
    --quick) QUICK=1 ;;
    --out) OUT="$2"; shift ;;
    --backbone) BACKBONE="$2"; shift ;;
    --workers) WORKERS="$2"; shift ;;
    --threads) THREADS="$2"; shift ;;
    -h|--help) sed -n '2,/^set -euo/p' "$0" | sed '$d'; exit 0 ;;
    *) echo "reproduce.sh: unknown argument $1 (see --help)" >&2; exit 2 ;;
  esac
  shift
done

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
PY="${PYTHON:-}"
if [[ -z "$PY" ]]; then
  if [[ -x "$ROOT/.venv/bin/python" ]]; then PY="$ROOT/.venv/bin/python"; else PY=python3; fi
fi
export OMP_NUM_THREADS="$THREADS"
ADAFUSE=("$PY" -m adafuse.cli)

if [[ $QUICK == 1 ]]; then
  OUT="${OUT:-runs/reproduce-quick}"
  FRAMES=160; RIG_FRAMES=80; BODY=capsule
  BB_SET=(epochs=1 max_steps_per_epoch=30 batch=4 model.depth=18 data.max_val_frames=16)
  FU_SET=(epochs=1 max_steps_per_epoch=8 batch_size=4 val_frames=8)
  EVAL_CONFIG="$ROOT/configs/experiment-quick.toml"
else
  OUT="${OUT:-runs/reproduce}"
  FRAMES=2000; RIG_FRAMES=400; BODY=mesh
  BB_SET=()
  FU_SET=()
  EVAL_CONFIG=""
fi
OTHER_RIGS=(ring4 ring6)
mkdir -p "$OUT"
OUT="$(cd "$OUT" && pwd)"
echo "== reproduce: out=$OUT quick=$QUICK python=$PY"

# mkconfig BASE DEST CLASS key=value ...: BASE (TOML, or "" for the defaults of CLASS) with dotted-key
# overrides (values parsed as TOML, else strings) written to DEST.
mkconfig() {
  local base="$1" dest="$2" cls="$3"; shift 3
  "$PY" - "$base" "$dest" "$cls" "$@" <<'PYEOF'
import sys, tomllib, importlib
import tomli_w
from adafuse.config import config_to_dict, merge_config
base, dest, cls, *sets = sys.argv[1:]
mod, name = cls.rsplit(".", 1)
C = getattr(importlib.import_module(mod), name)
data = tomllib.loads(open(base).read()) if base else {}
for s in sets:
    key, val = s.split("=", 1)
    try:
        v = tomllib.loads(f"v = {val}")["v"]
    except tomllib.TOMLDecodeError:
        v = val
    d = data
    *path, last = key.split(".")
    for p in path:
        d = d.setdefault(p, {})
    d[last] = v
cfg = merge_config(C(), data, where=dest)  # unknown keys are an error here already
open(dest, "w").write(tomli_w.dumps(config_to_dict(cfg)))
PYEOF
}

# 1. data: the occlusion-person rig and two other rigs (generalisation)
DATA="$OUT/data/occlusion-person"
"${ADAFUSE[@]}" generate --out "$DATA" --frames "$FRAMES" --seed 0 --rig occlusion-person --body "$BODY" \
  --config "$ROOT/configs/render-legacy.toml" \
  --workers "$WORKERS" --stats
for rig in "${OTHER_RIGS[@]}"; do
  "${ADAFUSE[@]}" generate --out "$OUT/data/$rig" --frames "$RIG_FRAMES" --seed 1 --rig "$rig" --body "$BODY" \
    --config "$ROOT/configs/render-legacy.toml" \
    --workers "$WORKERS" --stats
done

# 2. backbone (SimpleBaseline), unless a backbone was given (then fusion/eval folders are named after it)
RUN_TAG=""
if [[ -n "$BACKBONE" ]]; then
  case "$BACKBONE" in
    gt-noisy) RUN_TAG="-gt-noisy" ;;
    pretrained*) RUN_TAG="-pretrained" ;;
    *) RUN_TAG="-given" ;;
  esac
fi
if [[ -z "$BACKBONE" ]]; then
  BB_BASE=""
  [[ -f "$ROOT/configs/backbone-cpu.toml" ]] && BB_BASE="$ROOT/configs/backbone-cpu.toml"
  mkconfig "$BB_BASE" "$OUT/backbone.toml" adafuse.config.backbone.BackboneConfig \
    "data.root=\"$DATA\"" "run_dir=\"$OUT/backbone\"" "threads=$THREADS" "${BB_SET[@]}"
  "${ADAFUSE[@]}" train backbone --config "$OUT/backbone.toml" --resume
  if [[ $QUICK == 0 ]]; then  # the shipped backbone's three warm restarts: epochs 11-18, 19-40, 41-60
    for stage in continue stage3 stage4; do
      mkconfig "$ROOT/configs/backbone-cpu-$stage.toml" "$OUT/backbone-$stage.toml" \
        adafuse.config.backbone.BackboneConfig "data.root=\"$DATA\"" "run_dir=\"$OUT/backbone\"" "threads=$THREADS"
      "${ADAFUSE[@]}" train backbone --config "$OUT/backbone-$stage.toml" --resume
    done
  fi
  BACKBONE="$OUT/backbone/model.pt"
fi
echo "== backbone: $BACKBONE"

# 3. fusion weight nets: full, appearance-only, geometry-only on the main rig; full on each other rig
CACHE="$OUT/cache"
train_fusion() {  # NAME DATA MODE
  mkconfig "$ROOT/configs/fusion-cpu.toml" "$OUT/fusion$RUN_TAG-$1.toml" adafuse.config.train.FusionTrainConfig \
    "data=\"$2\"" "backbone=\"$BACKBONE\"" "out=\"$OUT/fusion$RUN_TAG/$1\"" "mode=\"$3\"" "threads=$THREADS" \
    "cache.dir=\"$CACHE\"" "${FU_SET[@]}"
  "${ADAFUSE[@]}" train fusion --config "$OUT/fusion$RUN_TAG-$1.toml" --resume
}
train_fusion full "$DATA" full
train_fusion appearance "$DATA" appearance
train_fusion geometry "$DATA" geometry
for rig in "${OTHER_RIGS[@]}"; do
  train_fusion "$rig" "$OUT/data/$rig" full
done

# 4. evaluation (reuses the validation heatmap caches of step 3)
RIG_ARGS=()
for rig in "${OTHER_RIGS[@]}"; do
  RIG_ARGS+=(--rig "$rig=$OUT/data/$rig,$OUT/fusion$RUN_TAG/$rig/weight_net.pt")
done
EVAL_ARGS=()
[[ -n "$EVAL_CONFIG" ]] && EVAL_ARGS+=(--config "$EVAL_CONFIG")
FU="$OUT/fusion$RUN_TAG"
"${ADAFUSE[@]}" evaluate --data "$DATA" --backbone "$BACKBONE" --fusion "$FU/full/weight_net.pt" \
  --fusion-appearance "$FU/appearance/weight_net.pt" --fusion-geometry "$FU/geometry/weight_net.pt" \
  "${RIG_ARGS[@]}" --cache "$CACHE" --out "$OUT/eval$RUN_TAG" --json "$OUT/results$RUN_TAG.json" "${EVAL_ARGS[@]}"
echo "== done: $OUT/eval$RUN_TAG/report.md"
