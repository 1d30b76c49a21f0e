//! The SIL loop through the C ABI: the runtime controller runs in another process, a C host built
//! on `unidex_runtime.h` (`runtime/examples/c/sil_bridge.c`), and this side is its robot. Each
//! controller call of [`crate::sil::SilPolicy`] (start, tick, clear fault) becomes one request on
//! the child's stdin and one reply on its stdout, in the wire format the C file documents. The
//! controller inside is the same code the in-process SIL runs, configured with the same limits, so
//! both give the same commands bit for bit (`tests/cli_sil.rs`).

use std::io::{BufReader, BufWriter, Read, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, ChildStdout, Command as Process, Stdio};

use unidex_runtime::{
    Command, ControllerConfig, Fault, Instant, LimitFlags, Mode, SafetyLimits, MAX_COUPLINGS,
};
use unidex_sim::observation::{ACTION_DIM, OBS_DIM};

use crate::{Result, TrainError};

const OP_INIT: u32 = 1;
const OP_START: u32 = 2;
const OP_TICK: u32 = 3;
const OP_CLEAR: u32 = 4;
const OP_QUIT: u32 = 5;

/// A running C host and the pipes to it.
pub struct Bridge {
    exe: PathBuf,
    child: Child,
    to: BufWriter<ChildStdin>,
    from: BufReader<ChildStdout>,
    /// The kernel the C host chose (`unidex_best_kernel()`).
    pub kernel: u32,
    fault: Option<Fault>,
    /// The request being written (reused: no allocation per tick).
    out: Vec<u8>,
}

fn bridge_error(exe: &Path, message: String) -> TrainError {
    TrainError::RunDir {
        path: exe.to_path_buf(),
        message,
    }
}

impl Bridge {
    /// Starts `exe` and sets its controller up with `config` at `tick_hz` / `policy_hz`, `limits`
    /// and the policy blob `blob`.
    pub fn start(
        exe: &Path,
        tick_hz: u32,
        policy_hz: u32,
        config: &ControllerConfig,
        limits: &SafetyLimits<ACTION_DIM>,
        blob: &[u8],
    ) -> Result<Self> {
        let mut child = Process::new(exe)
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .map_err(|e| bridge_error(exe, format!("could not start the C host: {e}")))?;
        let to = BufWriter::new(child.stdin.take().expect("piped stdin"));
        let from = BufReader::new(child.stdout.take().expect("piped stdout"));
        let mut b = Bridge {
            exe: exe.to_path_buf(),
            child,
            to,
            from,
            kernel: 0,
            fault: None,
            out: Vec::with_capacity(20 + 4 * OBS_DIM),
        };
        let mut m = Vec::with_capacity(4096 + blob.len());
        let u32s = |m: &mut Vec<u8>, v: &[u32]| v.iter().for_each(|x| m.extend(x.to_le_bytes()));
        let f32s = |m: &mut Vec<u8>, v: &[f32]| v.iter().for_each(|x| m.extend(x.to_le_bytes()));
        u32s(
            &mut m,
            &[
                OP_INIT,
                tick_hz,
                policy_hz,
                config.stale_after_ticks,
                config.hold_ticks,
            ],
        );
        for a in [
            &limits.position_min,
            &limits.position_max,
            &limits.velocity_max,
            &limits.acceleration_max,
            &limits.effort_max,
            &limits.stiffness,
            &limits.damping,
            &limits.safe_position,
            &limits.ramp_velocity,
        ] {
            f32s(&mut m, a);
        }
        u32s(&mut m, &limits.workspace.axes.map(u32::from));
        f32s(&mut m, &limits.workspace.min);
        f32s(&mut m, &limits.workspace.max);
        f32s(&mut m, &[limits.cartesian_speed_max]);
        u32s(&mut m, &[limits.coupling_count.min(MAX_COUPLINGS) as u32]);
        for c in &limits.couplings {
            u32s(&mut m, &[u32::from(c.i), u32::from(c.j)]);
            f32s(&mut m, &[c.a_i, c.a_j, c.bound]);
        }
        u32s(&mut m, &[OBS_DIM as u32]);
        m.extend((blob.len() as u64).to_le_bytes());
        m.extend(blob);
        b.send(&m)?;
        let rc = b.status("INIT")?;
        b.kernel = b.u32()?;
        if rc != 0 {
            return Err(bridge_error(
                exe,
                format!("the C host refused the controller set-up: status {rc}"),
            ));
        }
        Ok(b)
    }

    fn io(&self, what: &str, e: std::io::Error) -> TrainError {
        bridge_error(
            &self.exe,
            format!("the C host's pipe failed during {what}: {e}"),
        )
    }

    fn send(&mut self, bytes: &[u8]) -> Result<()> {
        self.to
            .write_all(bytes)
            .and_then(|_| self.to.flush())
            .map_err(|e| self.io("a request", e))
    }

    /// Sends the request built in `self.out`.
    fn send_out(&mut self) -> Result<()> {
        let out = std::mem::take(&mut self.out);
        let r = self.send(&out);
        self.out = out;
        r
    }

    /// Starts a request `op` in `self.out`, then the `u64`s and `f32`s given.
    fn request(&mut self, op: u32, words: &[u64], floats: &[f32]) {
        self.out.clear();
        self.out.extend(op.to_le_bytes());
        words.iter().for_each(|w| self.out.extend(w.to_le_bytes()));
        floats.iter().for_each(|x| self.out.extend(x.to_le_bytes()));
    }

    fn bytes<const K: usize>(&mut self) -> Result<[u8; K]> {
        let mut b = [0u8; K];
        self.from
            .read_exact(&mut b)
            .map_err(|e| self.io("a reply", e))?;
        Ok(b)
    }

    fn u32(&mut self) -> Result<u32> {
        Ok(u32::from_le_bytes(self.bytes()?))
    }

    fn f32s<const K: usize>(&mut self) -> Result<[f32; K]> {
        let mut out = [0.0f32; K];
        for v in &mut out {
            *v = f32::from_le_bytes(self.bytes()?);
        }
        Ok(out)
    }

    fn status(&mut self, what: &str) -> Result<i32> {
        let rc = i32::from_le_bytes(self.bytes()?);
        if rc < 0 && what != "INIT" {
            return Err(bridge_error(
                &self.exe,
                format!("the C host answered {what} with status {rc}"),
            ));
        }
        Ok(rc)
    }

    /// `unidex_controller_start` at `now_ns` from the measured `pose`.
    pub fn start_at(&mut self, now_ns: u64, pose: &[f32; ACTION_DIM]) -> Result<()> {
        self.request(OP_START, &[now_ns], pose);
        self.send_out()?;
        self.status("START").map(|_| ())
    }

    /// `unidex_controller_tick` at `now_ns` with the sample `values` stamped `stamp_ns`.
    pub fn tick(
        &mut self,
        now_ns: u64,
        stamp_ns: u64,
        values: &[f32; OBS_DIM],
    ) -> Result<Command<ACTION_DIM>> {
        self.request(OP_TICK, &[now_ns, stamp_ns], values);
        self.send_out()?;
        self.status("TICK")?;
        let stamp = u64::from_le_bytes(self.bytes()?);
        let position = self.f32s()?;
        let velocity = self.f32s()?;
        let [mode, limited, fault, policy_step] =
            [self.u32()?, self.u32()?, self.u32()?, self.u32()?];
        let mode = match mode {
            0 => Mode::Inactive,
            1 => Mode::Policy,
            2 => Mode::Hold,
            3 => Mode::SafeRamp,
            other => {
                return Err(bridge_error(
                    &self.exe,
                    format!("the C host sent mode {other}; expected 0..=3"),
                ))
            }
        };
        let fault = match fault {
            0 => None,
            c => Some(
                *Fault::ALL
                    .get(c as usize - 1)
                    .ok_or_else(|| bridge_error(&self.exe, format!("unknown fault code {c}")))?,
            ),
        };
        self.fault = fault;
        Ok(Command {
            stamp: Instant::from_nanos(stamp),
            position,
            velocity,
            mode,
            limited: LimitFlags(limited as u16),
            fault,
            policy_step: policy_step != 0,
        })
    }

    /// The fault latched as of the last tick (cleared by [`Bridge::clear_fault`]).
    pub fn fault(&self) -> Option<Fault> {
        self.fault
    }

    /// `unidex_controller_clear_fault`.
    pub fn clear_fault(&mut self) -> Result<()> {
        self.send(&OP_CLEAR.to_le_bytes())?;
        self.status("CLEAR")?;
        self.fault = None;
        Ok(())
    }
}

impl Drop for Bridge {
    fn drop(&mut self) {
        if self.send(&OP_QUIT.to_le_bytes()).is_ok() {
            let _ = self.bytes::<4>();
        }
        let _ = self.child.wait();
    }
}
