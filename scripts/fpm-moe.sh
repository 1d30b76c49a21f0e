#!/usr/bin/env bash
# UniDexFPM Table II on a subset of goal clusters (issue 15; docs/results.md): one PPO expert from
# scratch per cluster (assets/configs/fpm-cluster.toml with its `cluster` replaced), then one
# single expert (SE) on the union of the same clusters with as many iterations as all experts
# together (the same env steps in total), then `unidex fpm-moe`: the mixture (each goal routed to
# its cluster's expert) against the SE on the same goals and placements; then the paper's MoEF:
# each cluster's expert fine-tuned from the SE (`init_from`) for FT_ITERS iterations (default: as
# many as an expert from scratch), evaluated the same way. Every run has a seed of its own
# (expert k: 100 + k, SE: the base config's, MoEF expert k: 200 + k). Goals and clusters first
# (docs/training.md). Each expert is about 1 h on one core; a killed run resumes when the script
# is run again with the same arguments, finished runs are skipped.
#   scripts/fpm-moe.sh [OUT_DIR] [CLUSTER...]      (default runs/fpm-moe, clusters 2 17)
# ONLY=k trains only cluster k's expert (ONLY=se: only the SE; ONLY=mfk: only cluster k's MoEF
# expert), so that two can run side by side on one thread each:
#   ONLY=2 scripts/fpm-moe.sh runs/fpm-moe 2 17 &
#   ONLY=17 scripts/fpm-moe.sh runs/fpm-moe 2 17
#   scripts/fpm-moe.sh runs/fpm-moe 2 17          (the SE, the MoEF experts, then both tables)
set -euo pipefail
cd "$(dirname "$0")/.."
out="${1:-runs/fpm-moe}"
shift $(( $# < 1 ? $# : 1 ))
clusters=("$@")
[ ${#clusters[@]} -eq 0 ] && clusters=(2 17)
mkdir -p "$out"
cargo build --release --quiet -p unidex
bin=target/release/unidex
base=assets/configs/fpm-cluster.toml
iters=$(sed -n 's/^iterations = \([0-9]*\).*/\1/p' "$base")
train() { # NAME CONFIG
  [ -f "$out/$1/eval.json" ] && { echo "$1: done"; return; }
  resume=()
  [ -d "$out/$1/checkpoints" ] && resume=(--resume)
  "$bin" fpm --config "$2" --out "$out/$1" "${resume[@]}"
}
for k in "${clusters[@]}"; do
  sed -e "s/^cluster = 2$/cluster = $k/" -e "s/^seed = 1$/seed = $(( 100 + k ))/" "$base" > "$out/c$k.toml"
  [ -z "${ONLY:-}" ] || [ "$ONLY" = "$k" ] && train "c$k" "$out/c$k.toml"
done
union=$(IFS=,; echo "${clusters[*]}")
sed -e "s/^cluster = 2$/cluster = [$union]/" \
    -e "s/^iterations = $iters .*/iterations = $(( iters * ${#clusters[@]} ))/" "$base" > "$out/se.toml"
[ -z "${ONLY:-}" ] || [ "$ONLY" = se ] && train se "$out/se.toml"
# MoEF: each cluster's expert fine-tuned from the SE (init_from, a top-level key: after `seed`).
ft=${FT_ITERS:-$iters}
for k in "${clusters[@]}"; do
  sed -e "/^seed = 1$/a init_from = \"$out/se\"" \
      -e "s/^cluster = 2$/cluster = $k/" -e "s/^seed = 1$/seed = $(( 200 + k ))/" \
      -e "s/^iterations = $iters .*/iterations = $ft/" "$base" > "$out/mf$k.toml"
  [ -z "${ONLY:-}" ] || [ "$ONLY" = "mf$k" ] && train "mf$k" "$out/mf$k.toml"
done
[ -n "${ONLY:-}" ] && exit 0
for arm in moe moef; do
  prefix=c; [ "$arm" = moef ] && prefix=mf
  {
    echo "single = \"$out/se\""
    echo "eval_episodes = $(sed -n 's/^eval_episodes = \([0-9]*\).*/\1/p' "$base")"
    echo "[experts]"
    for k in "${clusters[@]}"; do echo "$k = \"$out/$prefix$k\""; done
  } > "$out/$arm.toml"
done
"$bin" fpm-moe --config "$out/moe.toml" --out "$out/table"
"$bin" fpm-moe --config "$out/moef.toml" --out "$out/table-moef"
