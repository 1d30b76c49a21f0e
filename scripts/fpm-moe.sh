#!/usr/bin/env bash
# UniDexFPM Table II on a subset of goal clusters (issue 15; docs/results.md): one PPO expert from
# scratch per cluster (assets/configs/fpm-cluster.toml with its `cluster` replaced), then one
# single expert (SE) on the union of the same clusters with as many iterations as all experts
# together (the same env steps in total), then `unidex fpm-moe`: the mixture (each goal routed to
# its cluster's expert) against the SE on the same goals and placements. Goals and clusters first
# (docs/training.md). Each expert is about 1 h on one core; a killed run resumes when the script
# is run again with the same arguments, finished runs are skipped.
#   scripts/fpm-moe.sh [OUT_DIR] [CLUSTER...]      (default runs/fpm-moe, clusters 2 17)
# ONLY=k trains only cluster k's expert (ONLY=se: only the SE), so that two can run side by side
# on one thread each:
#   ONLY=2 scripts/fpm-moe.sh runs/fpm-moe 2 17 &
#   ONLY=17 scripts/fpm-moe.sh runs/fpm-moe 2 17
#   scripts/fpm-moe.sh runs/fpm-moe 2 17          (the SE, then the table)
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
  sed -e "s/^cluster = 2$/cluster = $k/" "$base" > "$out/c$k.toml"
  [ -z "${ONLY:-}" ] || [ "$ONLY" = "$k" ] && train "c$k" "$out/c$k.toml"
done
union=$(IFS=,; echo "${clusters[*]}")
sed -e "s/^cluster = 2$/cluster = [$union]/" \
    -e "s/^iterations = $iters .*/iterations = $(( iters * ${#clusters[@]} ))/" "$base" > "$out/se.toml"
[ -n "${ONLY:-}" ] && [ "$ONLY" != se ] && exit 0
train se "$out/se.toml"
[ -n "${ONLY:-}" ] && exit 0
{
  echo "single = \"$out/se\""
  echo "eval_episodes = $(sed -n 's/^eval_episodes = \([0-9]*\).*/\1/p' "$base")"
  echo "[experts]"
  for k in "${clusters[@]}"; do echo "$k = \"$out/c$k\""; done
} > "$out/moe.toml"
"$bin" fpm-moe --config "$out/moe.toml" --out "$out/table"
