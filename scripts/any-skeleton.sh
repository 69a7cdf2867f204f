#!/usr/bin/env bash
# The committed command behind docs/any-skeleton.{md,json}: is the weight net joint-agnostic? Two weight nets on
# the same data and backbone, one trained on all 15 joints, one on the legs and torso only (9 joints,
# configs/experiment/any-skeleton.toml); both evaluated on every joint. The arms (shoulders, elbows, wrists) were
# never in the second net's loss: its figures on them measure the net on joints it was not trained on.
#
#   scripts/any-skeleton.sh          (~15-30 CPU-minutes on this machine; every step resumes)
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
PY="${PYTHON:-$ROOT/.venv/bin/python}"
export OMP_WAIT_POLICY=PASSIVE
OUT=runs/any-skeleton
mkdir -p "$OUT"
"$PY" -m adafuse.cli generate --out runs/data/op-small --frames 600 --seed 0 --size 256 --no-progress
sed -e '/^train_joints/d' -e "s#fusion-legs#fusion-all#" configs/experiment/any-skeleton.toml > "$OUT/fusion-all.toml"
"$PY" -m adafuse.cli train fusion --config "$OUT/fusion-all.toml" --resume --quiet
"$PY" -m adafuse.cli train fusion --config configs/experiment/any-skeleton.toml --resume --quiet
printf '[cache]\ndir = "%s/cache"\n' "$OUT" > "$OUT/eval.toml"
for net in all legs; do
  "$PY" -m adafuse.cli evaluate --data runs/data/op-small --backbone src/adafuse/assets/backbone-cpu/model.pt \
    --fusion "$OUT/fusion-$net/weight_net.pt" --config "$OUT/eval.toml" --no-sweep --quiet \
    --out "$OUT/eval-$net" --json "$OUT/results-$net.json"
done
"$PY" -m adafuse.eval.any_skeleton "$OUT/results-all.json" "$OUT/results-legs.json" --out docs/any-skeleton
