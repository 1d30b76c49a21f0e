//! AFL++ driver: `unidex-fuzz-afl TARGET` fuzzes the harness `unidex_fuzz::run(TARGET, ..)` in
//! persistent mode. Started by `scripts/fuzz.sh`, which builds it with `cargo afl build`.

fn main() {
    let target = std::env::args().nth(1).unwrap_or_default();
    if !unidex_fuzz::TARGETS.contains(&target.as_str()) {
        eprintln!(
            "usage: unidex-fuzz-afl TARGET (one of: {})",
            unidex_fuzz::TARGETS.join(", ")
        );
        std::process::exit(2);
    }
    afl::fuzz!(|data: &[u8]| {
        unidex_fuzz::run(&target, data);
    });
}
