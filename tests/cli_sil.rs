//! Software in the loop (`unidex sil`, issue 17): the shipped policy run by the runtime controller
//! at 1 kHz on a simulated clock keeps the success of the direct rollout through the runtime; with
//! every injected fault the commands stay inside the limits on every tick, the controller latches
//! the documented fault and holds, then ramps to the safe pose (or resumes after the host clears
//! it), and the recorded episode, opened with the official MCAP reader, has every tick and replays
//! bit-exactly.

use std::collections::BTreeMap;
use std::path::Path;

mod common;
use common::{run_ok, unidex};

const SHIPPED: &str = "assets/policies/ppo-box/policy.udx";

fn shipped() -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join(SHIPPED)
        .display()
        .to_string()
}

fn successes(out: &str) -> Vec<bool> {
    out.lines()
        .filter(|l| l.starts_with("episode "))
        .map(|l| l.contains("success=true"))
        .collect()
}

/// The `/unidex/sil/tick` messages of a recorded SIL episode, read with the `mcap` crate: (step,
/// mode, fault) per tick in log order, and the number of messages per topic.
/// One logged tick: env step, controller mode, latched fault.
type Tick = (u64, String, Option<String>);

fn ticks(path: &Path) -> (Vec<Tick>, BTreeMap<String, usize>) {
    let bytes = std::fs::read(path).unwrap();
    let mut out = Vec::new();
    let mut topics = BTreeMap::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        *topics.entry(m.channel.topic.clone()).or_default() += 1;
        if m.channel.topic == "/unidex/sil/tick" {
            let v: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
            out.push((
                v["step"].as_u64().unwrap(),
                v["mode"].as_str().unwrap().to_string(),
                v["fault"].as_str().map(String::from),
            ));
        }
    }
    (out, topics)
}

#[test]
fn sil_without_faults_keeps_the_success_of_the_direct_rollout() {
    let args = ["--episodes", "10", "--seed", "2"];
    let sil = run_ok(unidex().args(["sil"]).args(args));
    assert!(
        sil.contains("every command inside the limits: yes"),
        "{sil}"
    );
    assert!(
        sil.contains("faults: none") && !sil.contains("Observation at"),
        "{sil}"
    );
    let direct = run_ok(
        unidex()
            .args(["rollout", "--policy", &shipped(), "--categories", "box"])
            .args(args),
    );
    let (s, d) = (successes(&sil), successes(&direct));
    assert_eq!((s.len(), d.len()), (10, 10));
    let (ns, nd) = (
        s.iter().filter(|&&x| x).count(),
        d.iter().filter(|&&x| x).count(),
    );
    // The 1 kHz loop interpolates toward each target over a policy period, the direct rollout jumps
    // once per step (its braking rule near joint limits shortens those jumps), so single episodes
    // can go either way; the success count stays within two episodes (measured 8 vs 8 here; 74 vs
    // 78 of 100 over seeds 0-4, docs/results.md).
    assert!(
        ns >= 6 && ns.abs_diff(nd) <= 2,
        "SIL {ns}/10, direct {nd}/10"
    );
}

#[test]
fn every_injected_fault_keeps_the_commands_inside_the_limits_and_the_episode_replays() {
    let dir = tempfile::tempdir().unwrap();
    for (fault, latched) in [
        ("nan@30", Some("NonFiniteObservation")),
        ("range@30", Some("ObservationOutOfRange")),
        ("stale@30", Some("OutOfOrderTimestamp")),
        ("back@30", Some("ClockWentBackwards")),
        ("drop@30+5", Some("StaleObservation")),
        ("late@30+40", None),
    ] {
        let rec = dir
            .path()
            .join(format!("{}.mcap", fault.replace(['@', '+'], "-")));
        let out = run_ok(
            unidex()
                .args([
                    "sil",
                    "--episodes",
                    "1",
                    "--seed",
                    "2",
                    "--fault",
                    fault,
                    "--record",
                ])
                .arg(&rec),
        );
        assert!(
            out.contains("every command inside the limits: yes"),
            "{fault}: {out}"
        );
        let (ticks, topics) = ticks(&rec);
        assert_eq!(
            ticks.len(),
            200 * 17,
            "{fault}: every tick of the episode is logged"
        );
        assert!(topics["/unidex/sil/event"] >= 1, "{fault}: {topics:?}");
        match latched {
            Some(name) => {
                assert!(out.contains(name), "{fault}: {out}");
                // Hold (100 ms), then the ramp to the safe pose, to the end of the episode.
                let after: Vec<&Tick> = ticks.iter().filter(|t| t.2.is_some()).collect();
                assert!(
                    after.iter().all(|t| t.2.as_deref() == Some(name)),
                    "{fault}"
                );
                assert_eq!(
                    after.iter().filter(|t| t.1 == "Hold").count(),
                    100,
                    "{fault}"
                );
                assert_eq!(after.last().unwrap().1, "SafeRamp", "{fault}");
                assert!(
                    after.first().unwrap().0 >= 30,
                    "{fault}: latched before the fault"
                );
            }
            None => {
                assert!(out.contains("faults: none"), "{fault}: {out}");
                assert!(ticks.iter().all(|t| t.1 == "Policy"), "{fault}");
            }
        }
        let replay = run_ok(unidex().arg("replay").arg(&rec));
        assert!(replay.contains("replayed bit-exactly"), "{fault}: {replay}");
    }
    // With the host clearing the fault after 5 clean samples the policy takes over again.
    let out = run_ok(unidex().args([
        "sil",
        "--episodes",
        "1",
        "--seed",
        "2",
        "--fault",
        "nan@30",
        "--recover-after",
        "5",
    ]));
    assert!(
        out.contains("recoveries 1") && out.contains("inside the limits: yes"),
        "{out}"
    );
    let bad = unidex()
        .args(["sil", "--fault", "nan@soon"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&bad.stderr);
    assert!(
        !bad.status.success() && err.contains("--fault") && err.contains("KIND@STEP"),
        "{err}"
    );
}

#[path = "../runtime/tests/common/c_build.rs"]
mod c_build;

/// The same loop through the C ABI: `runtime/examples/c/sil_bridge.c`, a C host of the runtime
/// (the ros2_control shape: INIT/START in on_activate, one TICK per update()), compiled against the
/// header and the runtime staticlib, runs the controller while `unidex sil --bridge` is its robot.
/// With a fault injected and cleared, the recorded episodes are byte-identical to the in-process
/// SIL's, on whatever kernel the C host picks.
#[test]
fn sil_through_the_c_abi_records_the_same_bytes_as_in_process() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let dir = tempfile::tempdir().unwrap();
    let exe = c_build::build_c_host(
        &root.join("runtime"),
        &root.join("runtime/examples/c/sil_bridge.c"),
        &Path::new(env!("CARGO_TARGET_TMPDIR")).join("sil_bridge"),
        "sil_bridge",
    );
    let args = [
        "--episodes",
        "2",
        "--seed",
        "3",
        "--fault",
        "nan@60",
        "--recover-after",
        "10",
    ];
    let direct = run_ok(
        unidex()
            .arg("sil")
            .args(args)
            .arg("--record")
            .arg(dir.path().join("a.mcap")),
    );
    let bridged = run_ok(
        unidex()
            .arg("sil")
            .args(args)
            .arg("--record")
            .arg(dir.path().join("b.mcap"))
            .arg("--bridge")
            .arg(&exe),
    );
    assert!(bridged.starts_with("controller in the C host"), "{bridged}");
    let summary = |out: &str| -> Vec<String> {
        out.lines()
            .filter(|l| !l.starts_with("controller in the C host"))
            .map(|l| l.split(" -> ").next().unwrap().to_string())
            .collect()
    };
    assert_eq!(summary(&direct), summary(&bridged));
    assert!(direct.contains("recoveries 2"), "{direct}");
    for k in ["000", "001"] {
        let a = std::fs::read(dir.path().join(format!("a-{k}.mcap"))).unwrap();
        let b = std::fs::read(dir.path().join(format!("b-{k}.mcap"))).unwrap();
        assert!(a == b, "episode {k}: the recordings differ");
        let (ticks, _) = ticks(&dir.path().join(format!("b-{k}.mcap")));
        assert_eq!(ticks.len(), 3400);
        assert!(ticks
            .iter()
            .any(|t| t.2.as_deref() == Some("NonFiniteObservation")));
    }
    // A C host that is not one: a clear error naming it.
    let o = unidex()
        .args(["sil", "--episodes", "1", "--bridge", "/bin/true"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && err.contains("/bin/true") && err.contains("C host"),
        "{err}"
    );
}
