#!/usr/bin/env bash
# The Table 6 ablation with PPO on one category (issue 13, must-show 3; docs/results.md): three
# pipelines of assets/configs/ablation-ppo-box.toml that differ only in their curriculum (and the
# per-level cap that keeps the same total cap on env steps); the GeoCurriculum run goes on with one
# GiGSL cycle, so its SG_1 is the GeoCurriculum row and its SG_2 the "+ GiGSL" row. Each run is a
# few hours on 2 cores; a killed run resumes when the script is run again with the same arguments.
#   scripts/ablation-ppo.sh [OUT_DIR] [SEED] [VARIANT...]   (default runs/ablation-ppo, seed 5,
#                                                          variants geo ocl none)
# THREADS=N sets the runs' `threads` (the same bits on 1 and 2 threads), so that two variants can
# run side by side on one thread each, which gives more env steps per second on 2 cores than one
# run on both:
#   THREADS=1 scripts/ablation-ppo.sh runs/ablation-ppo 5 geo &
#   THREADS=1 scripts/ablation-ppo.sh runs/ablation-ppo 5 none ocl
#   scripts/ablation-ppo.sh runs/ablation-ppo 5      (once both are done: the table of all three)
# A resumed arm may run on another number of threads than it started with (the same bits), e.g.
# without THREADS once its neighbour has ended.
# Table 6 of several seeds (each arm's rows per seed, the seeds pooled) from finished arms:
#   target/release/examples/ablation_table OUT.md geo@5=runs/ablation-ppo/geo geo@6=... none@5=...
set -euo pipefail
cd "$(dirname "$0")/.."
out="${1:-runs/ablation-ppo}"
seed="${2:-5}"
shift $(( $# < 2 ? $# : 2 ))
variants=("$@")
[ ${#variants[@]} -eq 0 ] && variants=(geo ocl none)
mkdir -p "$out"
cargo build --release --quiet -p unidex -p unidex-trainer --examples --bins
bin=target/release/unidex
base=assets/configs/ablation-ppo-box.toml
for variant in "${variants[@]}"; do
  cfg="$out/$variant.toml"
  sed -e "s/^seed = 5$/seed = $seed/" "$base" > "$cfg"
  [ -n "${THREADS:-}" ] && sed -i -e "s/^threads = 2$/threads = $THREADS/" "$cfg"
  case "$variant" in
    geo) ;;
    ocl) sed -i -e 's/^curriculum = "geo"/curriculum = "ocl"/' \
                -e 's/^level_iterations = 4875 /level_iterations = 6500 /' \
                -e 's/^gigsl_iterations = 1 /gigsl_iterations = 0 /' "$cfg" ;;
    none) sed -i -e 's/^curriculum = "geo"/curriculum = "none"/' \
                 -e 's/^level_iterations = 4875 /level_iterations = 19500 /' \
                 -e 's/^gigsl_iterations = 1 /gigsl_iterations = 0 /' "$cfg" ;;
    *) echo "unknown variant $variant (geo, ocl or none)" >&2; exit 2 ;;
  esac
  resume=()
  [ -d "$out/$variant/stages" ] && resume=(--resume)
  "$bin" train --config "$cfg" --out "$out/$variant" "${resume[@]}"
done
# One table of every generalist's rows (each run's eval.md), Table 6 of this seed's arms, then the
# curves.
for variant in "${variants[@]}"; do
  echo "## $variant (seed $seed)"
  cat "$out/$variant/eval.md"
  echo
done | tee "$out/table6.md"
rows=()
for variant in "${variants[@]}"; do rows+=("$variant@$seed=$out/$variant"); done
target/release/examples/ablation_table "$out/table6-rows.md" "${rows[@]}"
args=()
for variant in "${variants[@]}"; do args+=("$variant=$out/$variant"); done
target/release/examples/ablation_plot "$out/ablation.png" "${args[@]}"
