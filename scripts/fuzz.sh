#!/usr/bin/env bash
# Fuzzes unidex's parsers with AFL++ on the stable toolchain (cargo-afl from crates.io).
#
#   scripts/fuzz.sh [--execs N] [--seconds S] [--smoke S] [TARGET ...]
#
# TARGET: policy_blob diffusion_blob mcap_log env_config train_config urdf mesh_obj mesh_stl (default: all).
# --execs N    stop each target after about N executions (default 10000000);
# --seconds S  stop each target after S seconds (with --execs: whichever comes first);
# --smoke S    CI mode: S seconds per target, no exec count, AFL's seed fixed; fail on any crash
#              or hang.
# --resume     continue each target's campaign in fuzz/out/TARGET (its queue, and its exec count
#              and run time in the printed row) instead of starting afresh from the seed corpus.
# Installs cargo-afl (pinned) and builds AFL++ with the system C compiler when missing, builds the
# instrumented driver in fuzz/afl, fuzzes each target from its seed corpus fuzz/corpus/TARGET into
# fuzz/out/TARGET (git-ignored), and prints one markdown row per target for docs/reliability.md.
# Exits non-zero when a target saved a crash or a hang: copy the file into fuzz/regressions/TARGET/,
# fix the parser, and `cargo test -p unidex-fuzz` keeps it fixed.
set -euo pipefail
cd "$(dirname "$0")/.."

CARGO_AFL_VERSION=0.18.2
execs=10000000
seconds=""
smoke=0
resume=0
targets=()
while [[ $# -gt 0 ]]; do
    case "$1" in
        --execs) execs="$2"; shift 2 ;;
        --seconds) seconds="$2"; shift 2 ;;
        --smoke) seconds="$2"; execs=""; smoke=1; shift 2 ;;
        --resume) resume=1; shift ;;
        -h|--help) sed -n '2,19p' "$0"; exit 0 ;;
        -*) echo "scripts/fuzz.sh: unknown option $1" >&2; exit 2 ;;
        *) targets+=("$1"); shift ;;
    esac
done
all=(policy_blob diffusion_blob mcap_log env_config train_config urdf mesh_obj mesh_stl)
[[ ${#targets[@]} -eq 0 ]] && targets=("${all[@]}")
for t in "${targets[@]}"; do
    [[ " ${all[*]} " == *" $t "* ]] || { echo "scripts/fuzz.sh: unknown target '$t' (one of: ${all[*]})" >&2; exit 2; }
done

if ! cargo afl --version >/dev/null 2>&1 || [[ "$(cargo afl --version)" != *"$CARGO_AFL_VERSION"* ]]; then
    cargo install cargo-afl --locked --version "$CARGO_AFL_VERSION"
fi
log=$(mktemp)
if ! cargo afl config --build >"$log" 2>&1 && ! grep -q "was already built" "$log"; then
    cat "$log" >&2; exit 1
fi
rm -f "$log"

(cd fuzz/afl && cargo afl build --release --locked --quiet)
driver=fuzz/afl/target/release/unidex-fuzz-afl

export AFL_SKIP_CPUFREQ=1 AFL_I_DONT_CARE_ABOUT_MISSING_CRASHES=1 AFL_NO_UI=1 \
    AFL_NO_AFFINITY=1 AFL_SKIP_CRASHES=0 AFL_FAST_CAL=1
status=0
echo "| target | execs | wall s | execs/s | corpus | edges found | bitmap coverage | crashes | hangs |"
echo "|---|---|---|---|---|---|---|---|---|"
for t in "${targets[@]}"; do
    out="fuzz/out/$t"
    input=(-i "fuzz/corpus/$t")
    if [[ "$resume" == 1 && -f "$out/default/fuzzer_stats" ]]; then
        input=(-i -)
    else
        rm -rf "$out"
        mkdir -p "$out"
    fi
    stop=()
    [[ -n "$execs" ]] && stop+=(-E "$execs")
    [[ -n "$seconds" ]] && stop+=(-V "$seconds")
    # CI: a fixed seed for AFL's own random choices, so a smoke run mutates the same way each time.
    [[ "$smoke" == 1 ]] && stop+=(-s 1)
    # -m 2048: an input that makes a parser allocate gigabytes is a crash, not a slow success.
    if ! cargo afl fuzz "${input[@]}" -o "$out" -m 2048 -t 1000 "${stop[@]}" -- "$driver" "$t" \
        >>"$out/afl.log" 2>&1; then
        echo "scripts/fuzz.sh: afl-fuzz failed on $t; last lines of $out/afl.log:" >&2
        tail -20 "$out/afl.log" >&2
        status=1
        continue
    fi
    stats="$out/default/fuzzer_stats"
    get() { awk -F' *: *' -v k="$1" '$1 == k { print $2 }' "$stats"; }
    crashes=$(get saved_crashes)
    hangs=$(get saved_hangs)
    echo "| $t | $(get execs_done) | $(get run_time) | $(get execs_per_sec) | $(get corpus_count) | $(get edges_found) | $(get bitmap_cvg) | $crashes | $hangs |"
    if [[ "$crashes" != 0 || "$hangs" != 0 ]]; then
        echo "scripts/fuzz.sh: $t saved crashes or hangs: $(ls "$out"/default/crashes "$out"/default/hangs 2>/dev/null | grep -v README | tr '\n' ' ')" >&2
        status=1
    fi
done
exit "$status"
