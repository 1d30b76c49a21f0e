#!/usr/bin/env bash
# The demo-count study of issue 16 (UniDexFPM Fig. 4): one diffusion config run with 1, 5 and 20
# demos per task (the diffusion student and BC, no DAgger, no runtime rows), then a table of the
# train / unseen-object / unseen-category success of both against the demo count. Each run resumes
# if started (`unidex diffusion` on the same folder), so the script can be stopped and run again.
#   scripts/diffusion-demos.sh CONFIG OUT_DIR [COUNT...]      (default counts 1 5 20)
#   e.g. scripts/diffusion-demos.sh assets/configs/diffusion-ppo-box.toml runs/demo-count
set -euo pipefail
cd "$(dirname "$0")/.."
if [ $# -lt 2 ]; then
  echo "usage: scripts/diffusion-demos.sh CONFIG OUT_DIR [COUNT...]" >&2
  exit 2
fi
config="$1"
out="$2"
shift 2
counts=("$@")
[ ${#counts[@]} -eq 0 ] && counts=(1 5 20)
grep -q '^per_task = ' "$config" || { echo "$config: no 'per_task = ' line under [demos]" >&2; exit 2; }
mkdir -p "$out"
cargo build --release --quiet -p unidex
bin=target/release/unidex
for n in "${counts[@]}"; do
  cfg="$out/demos-$n.toml"
  # At least 20 attempts per task, so a count of 20 can be reached.
  sed -e "s/^per_task = .*/per_task = $n/" \
      -e "s/^attempts = .*/attempts = $(( n > 20 ? n : 20 ))/" \
      -e "s/^enabled = true/enabled = false/" "$config" > "$cfg"
  grep -q '^eval_runtime' "$cfg" || sed -i -e '0,/^\[/s//eval_runtime = false\n\n[/' "$cfg"
  [ -f "$out/demos-$n/eval.json" ] || "$bin" diffusion --config "$cfg" --out "$out/demos-$n"
done
python3 - "$out" "${counts[@]}" <<'PY' | tee "$out/demo-count.md"
import json, sys
out, counts = sys.argv[1], sys.argv[2:]
print("| demos per task | demos | diffusion train / unseen objects / unseen categories | BC train / unseen objects / unseen categories |")
print("|---:|---:|---|---|")
for n in counts:
    e = json.load(open(f"{out}/demos-{n}/eval.json"))
    row = lambda who: " / ".join(f"{100 * r['success_rate']:.1f}%" for r in e[who])
    print(f"| {n} | {e['demos']} | {row('diffusion')} | {row('bc')} |")
PY
