#!/usr/bin/env bash
# The quick end-to-end run (issue 17; docs/results.md, "The quick end-to-end run"): the whole
# pipeline of assets/configs/quick.toml (geometry -> GeoClustering -> GeoCurriculum with PPO -> two
# GiGSL cycles -> evaluation), then the chosen generalist exported to the runtime's int8 blob and
# rolled out through the 1 kHz runtime on every split, then the report. A killed run resumes when
# the script is run again with the same folder.
#   scripts/quick.sh [RUN_DIR]     (default runs/quick)
set -euo pipefail
cd "$(dirname "$0")/.."
run="${1:-runs/quick}"
cargo build --release --quiet -p unidex
bin=target/release/unidex
start=$(date +%s)
resume=()
[ -d "$run/stages" ] && resume=(--resume)
"$bin" train --config assets/configs/quick.toml --out "$run" "${resume[@]}"
"$bin" export --run "$run" --out "$run/policy.udx"
# Every evaluation episode of each split (4 tasks x 25 starts; 5 objects x 25 starts), the int8
# blob in the runtime's Controller with the safety layer; the first episode of each split to MCAP.
"$bin" demo --policy "$run/policy.udx" --episodes 125 --out "$run/demo"
"$bin" report --run "$run"
echo "quick run: $(( $(date +%s) - start )) s; report: $run/report/report.md"
