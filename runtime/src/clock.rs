//! Time: a monotonic instant in nanoseconds, the [`Clock`] trait and a [`MockClock`] for tests.

use core::cell::Cell;

/// A point in time, nanoseconds since an arbitrary (host-defined) epoch.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct Instant(u64);

impl Instant {
    /// From nanoseconds.
    #[must_use]
    pub const fn from_nanos(ns: u64) -> Self {
        Instant(ns)
    }

    /// From microseconds.
    #[must_use]
    pub const fn from_micros(us: u64) -> Self {
        Instant(us.saturating_mul(1_000))
    }

    /// From milliseconds.
    #[must_use]
    pub const fn from_millis(ms: u64) -> Self {
        Instant(ms.saturating_mul(1_000_000))
    }

    /// Nanoseconds since the epoch.
    #[must_use]
    pub const fn as_nanos(self) -> u64 {
        self.0
    }

    /// `self - earlier` in nanoseconds, 0 if `earlier` is later.
    #[must_use]
    pub const fn nanos_since(self, earlier: Instant) -> u64 {
        self.0.saturating_sub(earlier.0)
    }

    /// `self + ns` (saturating).
    #[must_use]
    pub const fn add_nanos(self, ns: u64) -> Instant {
        Instant(self.0.saturating_add(ns))
    }
}

/// A monotonic time source (e.g. `CLOCK_MONOTONIC` on Linux, a hardware timer on a MCU).
pub trait Clock {
    /// The current time.
    fn now(&self) -> Instant;
}

/// A clock that only moves when told to; tests of the 1 kHz loop advance it instead of sleeping.
#[derive(Debug, Default)]
pub struct MockClock {
    now: Cell<u64>,
}

impl MockClock {
    /// A mock clock reading `start`.
    #[must_use]
    pub const fn new(start: Instant) -> Self {
        MockClock {
            now: Cell::new(start.0),
        }
    }

    /// Move the clock forward by `ns` nanoseconds.
    pub fn advance(&self, ns: u64) {
        self.now.set(self.now.get().saturating_add(ns));
    }

    /// Set the clock to `t` (may go backwards, to test that the controller rejects it).
    pub fn set(&self, t: Instant) {
        self.now.set(t.0);
    }
}

impl Clock for MockClock {
    fn now(&self) -> Instant {
        Instant(self.now.get())
    }
}
