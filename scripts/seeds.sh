#!/usr/bin/env bash
# One training config on several seeds (issue 13, must-show 1: "for 3 seeds"), then a table of
# every seed's eval row and training curve: the measured figures of docs/results.md, "PPO from
# scratch (issue 13) — one task". Each run resumes if started (`unidex train --resume`), so the
# script can be stopped and run again. About 9 minutes per seed alone on 2 cores for
# assets/configs/ppo-one-task.toml.
#   scripts/seeds.sh CONFIG OUT_DIR SEED...
#   e.g. scripts/seeds.sh assets/configs/ppo-one-task.toml runs/seeds 5 6 7
set -euo pipefail
cd "$(dirname "$0")/.."
if [ $# -lt 3 ]; then
  echo "usage: scripts/seeds.sh CONFIG OUT_DIR SEED..." >&2
  exit 2
fi
config="$1"
out="$2"
shift 2
grep -q '^seed = ' "$config" || { echo "$config: no top-level 'seed = ' line to replace" >&2; exit 2; }
mkdir -p "$out"
cargo build --release --quiet -p unidex
bin=target/release/unidex
for seed in "$@"; do
  cfg="$out/seed-$seed.toml"
  sed -e "s/^seed = .*/seed = $seed/" "$config" > "$cfg"
  run="$out/seed-$seed"
  resume=()
  [ -d "$run/checkpoints" ] && resume=(--resume)
  [ -f "$run/eval.json" ] || "$bin" train --config "$cfg" --out "$run" "${resume[@]}"
done
python3 - "$out" "$@" <<'EOF' | tee "$out/seeds.md"
import glob, json, sys, tomllib
out, seeds = sys.argv[1], sys.argv[2:]
print("| seed | first sticky success in training | training success >= 20% / >= 50% / >= 80% | "
      "training success at the end | eval train, last step (sticky) | policy evaluated | env steps "
      "(training + validation) | wall |")
print("|---:|---:|---|---:|---:|---|---:|---:|")
hits = 0
for s in seeds:
    run = f"{out}/seed-{s}"
    rows = [json.loads(l) for l in open(f"{run}/metrics.jsonl")]
    ev = [r for r in rows if r["success_rate"] is not None]
    def first(pred):
        r = next((r for r in ev if pred(r)), None)
        return f"{r['env_steps'] / 1e6:.2f} M" if r else "never"
    reach = " / ".join(first(lambda r, t=t: r["success_rate"] >= t) for t in (0.2, 0.5, 0.8))
    train = next(x for x in json.load(open(f"{run}/eval.json")) if x["split"] == "train")
    hits += train["success_rate"] >= 0.8
    # Snapshot selection (train.select_every): the evaluated policy is the kept snapshot, and the
    # validation episodes are env steps too.
    best = sorted(glob.glob(f"{run}/best/iter-*/validation.json"))
    policy, validation = f"last (iteration {rows[-1]['iteration']})", 0
    if best:
        v = json.load(open(best[-1]))
        policy = f"iteration {v['iteration']} ({v['successes']}/{v['episodes']} validation)"
        cfg = tomllib.load(open(f"{run}/config.toml", "rb"))
        length = cfg.get("env", {}).get("episode_length", 200)
        validation = sum("validation_success" in r for r in rows) * v["episodes"] * length
    steps = rows[-1]["env_steps"]
    print(f"| {s} | {first(lambda r: r['sticky_success_rate'] > 0)} | {reach} | "
          f"{ev[-1]['success_rate']:.0%} | **{train['success_rate']:.0%}** "
          f"({train['sticky_success_rate']:.0%}) | {policy} | {(steps + validation) / 1e6:.3f} M "
          f"({steps / 1e6:.3f} + {validation / 1e6:.3f}) | {rows[-1]['wall_s']:.0f} s |")
print(f"\n{hits} of {len(seeds)} seeds reach >= 80% (eval train, last step).")
EOF
