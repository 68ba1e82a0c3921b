#!/usr/bin/env bash
# The runs behind the demo's frame size and step counts (src/experiments/tiny.rs):
# RAFT-small trained from scratch with the demo's pre-training config on synthetic chairs of
# seed 7 (the demo's data is seed 2023, so nothing here looks at the demo's validation split),
# then evaluated (12 iterations) on seed 7's validation pairs.
#
#   scripts/tiny_recipe_runs.sh OUT [CASE ...]
#
# CASE is NAME:FRAMES:STEPS[:KEY=VALUE;...], FRAMES 96 (96x128) or 192 (192x256); without
# cases, the table of src/experiments/tiny.rs. Each case prints one line: name, frames, steps,
# seconds, the validation Overall EPE. The zero-flow EPE of each split (the ratio's
# denominator): `cargo run --release --example upsampling_floor -- 192 256 800 7` (and 96 128).
# Later --set values win, so a case may change the iterations. Needs a release build; the 12
# default cases take about 65 min on 2 cores.
set -euo pipefail
out=${1:?usage: scripts/tiny_recipe_runs.sh OUT [CASE ...]}
shift
cases=("$@")
if [ ${#cases[@]} -eq 0 ]; then
  cases=(
    'f96-600:96:600'
    'f192-600:192:600'
    'f192-1200:192:1200'
    'f192-2400:192:2400'
    'f192-4000:192:4000'
    'f192-6000:192:6000'
    'f192-b4-600:192:600:TRAIN.BATCH_SIZE=4'
    'f192-lr15-1200:192:1200:OPTIMIZER.LR=0.0015;SCHEDULER.LR=0.0015'
    'f192-noaug-1200:192:1200:AUGMENT.SPATIAL_PROB=0;AUGMENT.STRETCH_PROB=0;AUGMENT.H_FLIP_PROB=0;AUGMENT.V_FLIP_PROB=0;AUGMENT.ERASER_PROB=0;AUGMENT.COLOR_PROB=0'
    'f192-it4-1200:192:1200:MODEL.ITERS=4;CRITERION.VAL_ITERS=4'
    'f192-c64b4-1200:192:1200:TRAIN.BATCH_SIZE=4;TRAIN.IMAGE_SIZE=[64,96]'
    'f192-whole-b1-600:192:600:TRAIN.BATCH_SIZE=1;TRAIN.IMAGE_SIZE=[192,256]'
  )
fi
bin=$(dirname "$0")/../target/release/focusflow
mkdir -p "$out"

data() { # data SIZE: seed 7's 800 pairs of SIZE x (4/3 SIZE) and their ORB masks, once
  local dir=$out/data$1
  if [ ! -d "$dir/mask" ]; then
    "$bin" synth chairs --out "$dir" --pairs 800 --height "$1" --width $(($1 * 4 / 3)) \
      --seed 7 --val-fraction 0.05 >/dev/null
    "$bin" keypoints --detector orb --dataset chairs --root "$dir/FlyingChairs_release" \
      --out "$dir/mask" >/dev/null
  fi
  echo "$dir"
}

# the demo's pre-training config (written by `focusflow demo`), made once from a quick demo
if [ ! -f "$out/pretrain.toml" ]; then
  "$bin" demo --quick --out "$out/quick-demo" >/dev/null
  cp "$out/quick-demo/pretrain/config.toml" "$out/pretrain.toml"
fi

for case in "${cases[@]}"; do
  IFS=: read -r name frames steps sets <<<"$case"
  dir=$(data "$frames")
  args=(--set "TRAIN.DATA_ROOT=\"$dir\"" --set "TRAIN.NUM_STEPS=$steps"
        --set MODEL.ITERS=6 --set CRITERION.VAL_ITERS=12)
  IFS=";" read -ra kv <<<"${sets:-}"
  for s in "${kv[@]}"; do args+=(--set "$s"); done
  run=$out/runs/$name
  start=$(date +%s)
  [ -f "$run/validation.json" ] || "$bin" train --config "$out/pretrain.toml" --out "$run" "${args[@]}" >"$out/$name.log" 2>&1
  secs=$(($(date +%s) - start))
  epe=$(grep -o '"overall_epe": *[0-9.]*' "$run/validation.json" | head -1 | grep -o '[0-9.]*$')
  echo "$name frames $frames steps $steps: ${secs} s, validation EPE $epe"
done
