#!/usr/bin/env bash
# The Slurm executor, tested for real (issue 17): starts a one-node Slurm cluster on this machine
# (scripts/slurm-up.sh: Debian's slurm-wlm and munge, slurmctld + slurmd on loopback), runs the
# tiny pipeline with its vision stages through it (tiny-vision-pipeline.toml; `unidex train
# --executor slurm`: every batch of ready stages one sbatch job array, the state and the vision
# specialists as arrays of two), runs the same config on the local pool, and compares every tensor
# file and every stage result. Then a job that fails (the jobs' binary replaced by /bin/false): the driver must
# stop naming the stage, the Slurm job, its state and its log; and a stage whose lock a live
# process holds: the driver must wait for it without submitting it, and stop naming the stage
# and the holder when the holder goes without a result.
# CI runs it (.ci/run); by hand: scripts/slurm-test.sh [WORK_DIR]
set -euo pipefail
cd "$(dirname "$0")/.."
export RUST_BACKTRACE=0 # the error messages, not backtraces, are what is checked and shown
scripts/slurm-up.sh
cargo build --quiet -p unidex
bin=$PWD/target/debug/unidex
work=${1:-$(mktemp -d /tmp/unidex-slurm.XXXXXX)}
mkdir -p "$work"
rm -rf "$work/slurm" "$work/local" "$work/failed" "$work/locked" "$work/locked.log"
cfg=assets/configs/tiny-vision-pipeline.toml

echo "== the tiny pipeline through Slurm"
"$bin" train --config $cfg --out "$work/slurm" --executor slurm --poll-s 0.5
arrays=$(ls "$work/slurm/slurm/"*.sh | wc -l)
logs=$(ls "$work/slurm/slurm/"*.log | wc -l)
echo "   $arrays job arrays, $logs task logs in $work/slurm/slurm"
echo "== the same config on the local pool"
"$bin" train --config $cfg --out "$work/local"

echo "== every tensor file and stage result equal"
python3 - "$work/slurm" "$work/local" <<'PY'
import hashlib, json, pathlib, struct, sys
a, b = (pathlib.Path(p) for p in sys.argv[1:3])
def digest(path):
    # Every tensor's name, dtype, shape and bytes, and the metadata but its `threads` entry (how
    # many threads the stage ran on: the local pool splits the cores between parallel stages).
    raw = path.read_bytes()
    n = struct.unpack("<Q", raw[:8])[0]
    header = json.loads(raw[8:8 + n])
    meta = header.pop("__metadata__", {})
    meta.pop("threads", None)
    h = hashlib.sha256(json.dumps([header, meta], sort_keys=True).encode())
    h.update(raw[8 + n:])
    return h.hexdigest()
def tensors(root):
    return {str(p.relative_to(root)): digest(p) for p in sorted(root.rglob("*.safetensors"))}
ta, tb = tensors(a), tensors(b)
assert ta, f"no tensor files under {a}"
assert ta.keys() == tb.keys(), sorted(set(ta) ^ set(tb))
bad = [k for k in ta if ta[k] != tb[k]]
assert not bad, f"tensor files differ: {bad}"
def results(root):
    out = {}
    for p in sorted(root.glob("stages/*/result.json")):
        r = json.loads(p.read_text())
        r["record"].pop("wall_s", None)
        out[p.parent.name] = r
    return out
ra, rb = results(a), results(b)
assert ra and ra == rb, "stage results differ"
ma = json.loads((a / "pipeline.json").read_text())
assert ma["finished"], "the Slurm run did not finish"
assert not list(a.glob("stages/*/lock")), "a lock was left behind"
print(f"   {len(ta)} tensor files and {len(ra)} stage results identical")
PY

echo "== a stage whose job fails is named with its Slurm job and log"
set +e
msg=$("$bin" train --config $cfg --out "$work/failed" --executor slurm --poll-s 0.5 --slurm-bin /bin/false 2>&1)
rc=$?
set -e
echo "$msg" | tail -n 1
[ $rc -ne 0 ] || { echo "FAIL: the run went on after a failed job" >&2; exit 1; }
echo "$msg" | grep -q "slurm/[0-9]*_0.log: stage 001-geometry ended in Slurm job [0-9]*_0 without a result (JobState=FAILED ExitCode=1:0)" \
  || { echo "FAIL: the error does not name the stage, job, state and log" >&2; exit 1; }

echo "== a stage locked by a live process is waited for, not submitted again"
sleep 600 & holder=$!
"$bin" stage --run "$work/locked" --config $cfg >/dev/null
mkdir -p "$work/locked/stages/001-geometry"
printf '{"host":"%s","pid":%d,"start_ticks":null,"slurm_job":null,"since_unix_s":0}' \
  "$(cat /proc/sys/kernel/hostname)" "$holder" > "$work/locked/stages/001-geometry/lock"
"$bin" train --out "$work/locked" --resume --executor slurm --poll-s 0.5 > "$work/locked.log" 2>&1 & driver=$!
for _ in $(seq 1 60); do
  grep -q "001-geometry: running already (pid $holder" "$work/locked.log" && break
  sleep 0.5
done
sleep 2
grep -q "001-geometry: running already (pid $holder" "$work/locked.log" \
  || { echo "FAIL: the driver did not wait for the lock's holder" >&2; cat "$work/locked.log" >&2; exit 1; }
if ls "$work/locked/slurm/"*.sh >/dev/null 2>&1; then
  echo "FAIL: a locked stage was submitted" >&2; exit 1
fi
kill $holder
set +e
wait $driver
rc=$?
set -e
tail -n 1 "$work/locked.log"
[ $rc -ne 0 ] || { echo "FAIL: the driver went on without the stage's result" >&2; exit 1; }
grep -q "stage 001-geometry was let go by its holder (pid $holder" "$work/locked.log" \
  || { echo "FAIL: the error does not name the stage and its holder" >&2; exit 1; }
echo "slurm-test: passed"
