//! Latched faults and per-command limit flags.

/// A condition that stops the policy until the host clears it ([`crate::Controller::clear_fault`]).
/// While a fault is latched the controller holds, then ramps to the safe pose.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum Fault {
    /// An observation contained NaN or ±Inf.
    NonFiniteObservation,
    /// An observation value was outside the range stored in the policy blob.
    ObservationOutOfRange,
    /// An observation slice had the wrong length.
    ObservationShape,
    /// An observation timestamp was older than the last accepted one.
    OutOfOrderTimestamp,
    /// An observation timestamp was later than the tick time.
    FutureTimestamp,
    /// No fresh observation for longer than the watchdog allows.
    StaleObservation,
    /// The tick time went backwards.
    ClockWentBackwards,
}

impl Fault {
    /// Every fault, in code order.
    pub const ALL: [Fault; 7] = [
        Fault::NonFiniteObservation,
        Fault::ObservationOutOfRange,
        Fault::ObservationShape,
        Fault::OutOfOrderTimestamp,
        Fault::FutureTimestamp,
        Fault::StaleObservation,
        Fault::ClockWentBackwards,
    ];

    /// Stable code (1-based; 0 means "no fault" in the C ABI).
    #[must_use]
    pub const fn code(self) -> u32 {
        match self {
            Fault::NonFiniteObservation => 1,
            Fault::ObservationOutOfRange => 2,
            Fault::ObservationShape => 3,
            Fault::OutOfOrderTimestamp => 4,
            Fault::FutureTimestamp => 5,
            Fault::StaleObservation => 6,
            Fault::ClockWentBackwards => 7,
        }
    }

    /// Bit of this fault in a fault mask (`1 << (code - 1)`).
    #[must_use]
    pub const fn bit(self) -> u32 {
        1 << (self.code() - 1)
    }
}

/// Which limits shaped a command (bit set), so a host can log why a target was not followed.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub struct LimitFlags(pub u16);

impl LimitFlags {
    /// No limit was active.
    pub const NONE: LimitFlags = LimitFlags(0);
    /// A joint position limit clipped the target.
    pub const POSITION: LimitFlags = LimitFlags(1);
    /// A joint velocity limit clipped the target.
    pub const VELOCITY: LimitFlags = LimitFlags(1 << 1);
    /// A joint acceleration limit (or braking distance) clipped the target.
    pub const ACCELERATION: LimitFlags = LimitFlags(1 << 2);
    /// The effort limit clipped the target.
    pub const EFFORT: LimitFlags = LimitFlags(1 << 3);
    /// The effort limit could not be met within the rate limits (moved towards it at full rate).
    pub const EFFORT_UNREACHABLE: LimitFlags = LimitFlags(1 << 4);
    /// The hand-root workspace box clipped the target.
    pub const WORKSPACE: LimitFlags = LimitFlags(1 << 5);
    /// The projection onto the Cartesian speed ball / coupling halfspaces moved the target.
    pub const PROJECTED: LimitFlags = LimitFlags(1 << 6);
    /// A coupled constraint is still violated (by more than the tolerance) after projection.
    pub const COUPLED_UNMET: LimitFlags = LimitFlags(1 << 7);
    /// The acceleration limit had to be dropped to keep position and velocity limits.
    pub const ACCELERATION_DROPPED: LimitFlags = LimitFlags(1 << 8);
    /// The target contained NaN/Inf and was replaced by the previous command.
    pub const NON_FINITE_TARGET: LimitFlags = LimitFlags(1 << 9);

    /// Whether every bit of `other` is set.
    #[must_use]
    pub const fn contains(self, other: LimitFlags) -> bool {
        self.0 & other.0 == other.0
    }

    /// Union.
    #[must_use]
    pub const fn union(self, other: LimitFlags) -> LimitFlags {
        LimitFlags(self.0 | other.0)
    }

    /// Set the bits of `other`.
    pub fn insert(&mut self, other: LimitFlags) {
        self.0 |= other.0;
    }
}
