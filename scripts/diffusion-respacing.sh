#!/usr/bin/env bash
# The sampling-steps study of issue 16: one diffusion config trained once (all K steps), then the
# same trained student evaluated again sampled with S < K of its steps (`sampling_steps = S`: the
# schedule respaced, docs/training/diffusion.md), on the same seeded episodes, f32 and int8
# through the runtime. Each S is a folder holding copies of the trained run's demos, normaliser
# and student checkpoints, so `unidex diffusion` resumes the student at its last step and only
# evaluates (and exports the respaced blob); then one table of every S.
#   scripts/diffusion-respacing.sh CONFIG OUT_DIR [S...]      (default S: 5 4 3 2 1)
#   e.g. scripts/diffusion-respacing.sh assets/configs/diffusion-one-task.toml runs/respacing
set -euo pipefail
cd "$(dirname "$0")/.."
if [ $# -lt 2 ]; then
  echo "usage: scripts/diffusion-respacing.sh CONFIG OUT_DIR [S...]" >&2
  exit 2
fi
config="$1"
out="$2"
shift 2
steps=("$@")
[ ${#steps[@]} -eq 0 ] && steps=(5 4 3 2 1)
k=$(sed -n 's/^diffusion_steps = \([0-9]*\).*/\1/p' "$config")
[ -n "$k" ] || { echo "$config: no 'diffusion_steps = K' line" >&2; exit 2; }
grep -q '^sampling_steps' "$config" && { echo "$config: sets sampling_steps already" >&2; exit 2; }
mkdir -p "$out"
cargo build --release --quiet -p unidex
bin=target/release/unidex
full="$out/s$k"
[ -f "$full/eval.json" ] || "$bin" diffusion --config "$config" --out "$full"
for s in "${steps[@]}"; do
  [ "$s" -lt "$k" ] || { echo "S = $s: expected fewer than K = $k steps" >&2; exit 2; }
  dir="$out/s$s"
  [ -f "$dir/eval.json" ] && continue
  mkdir -p "$dir"
  cp -r "$full/demos" "$full/obs_norm.json" "$full/metrics.jsonl" "$full"/*.safetensors "$dir/"
  sed -e "s/^diffusion_steps = $k\$/diffusion_steps = $k\nsampling_steps = $s/" "$config" > "$out/s$s.toml"
  "$bin" diffusion --config "$out/s$s.toml" --out "$dir"
done
python3 - "$out" "$k" "${steps[@]}" <<'PY' | tee "$out/respacing.md"
import json, sys
out, counts = sys.argv[1], sys.argv[2:]
print("| sampling steps | f32 student: success / sticky per split | int8 student (runtime): success / sticky per split |")
print("|---:|---|---|")
for s in counts:
    e = json.load(open(f"{out}/s{s}/eval.json"))
    row = lambda who: " · ".join(
        f"{r['split']} {100 * r['success_rate']:.0f}% / {100 * r['sticky_success_rate']:.0f}%" for r in e[who])
    print(f"| {s} | {row('diffusion')} | {row('diffusion_runtime') or '—'} |")
PY
