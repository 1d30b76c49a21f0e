#!/usr/bin/env bash
# The mid-size ablation (docs/results.md, "Geometry-aware ablation"): three pipelines of
# assets/configs/ablation-mid.toml that differ only in their curriculum, every generalist evaluated
# on 500 episodes per split, then the Fig. 4-style plot. The GeoCurriculum row is SG_1 of the
# GeoCurriculum + GiGSL run. About an hour on 2 cores.
#   scripts/ablation.sh [OUT_DIR] [SEED]     (default runs/ablation, seed 1; resumes started runs)
set -euo pipefail
cd "$(dirname "$0")/.."
out="${1:-runs/ablation}"
seed="${2:-1}"
mkdir -p "$out"
cargo build --release --quiet -p unidex -p unidex-trainer --examples --bins
bin=target/release/unidex
base=assets/configs/ablation-mid.toml
for variant in geo ocl none; do
  cfg="$out/$variant.toml"
  sed -e "s/^seed = 1$/seed = $seed/" "$base" > "$cfg"
  if [ "$variant" != geo ]; then
    sed -i -e "s/^curriculum = \"geo\"/curriculum = \"$variant\"/" \
           -e 's/^gigsl_iterations = 2/gigsl_iterations = 0/' "$cfg"
  fi
  resume=()
  [ -d "$out/$variant/stages" ] && resume=(--resume)
  "$bin" train --config "$cfg" --out "$out/$variant" "${resume[@]}"
done
# Every generalist (the stages named in gigsl.json), 10 fresh drop poses per evaluated object.
for variant in none ocl geo; do
  run="$out/$variant"
  for stage in $(grep -o '"stage": *"[^"]*"' "$run/gigsl.json" | sed 's/.*"\([^"]*\)"$/\1/'); do
    checkpoint=$(ls -d "$run/stages/$stage/checkpoints/iter-"* | tail -1)
    "$bin" eval --run "$run" --checkpoint "$checkpoint" --rotations 10
  done
done | tee "$out/eval500.md"
target/release/examples/ablation_plot "$out/ablation.png" \
  "No curriculum=$out/none" "OCL=$out/ocl" "GeoCurriculum, then GiGSL=$out/geo"
