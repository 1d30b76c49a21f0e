//! Element-wise loops compiled once more for the CPU's widest vectors, with the same bits.
//!
//! The crate is built for baseline x86-64, so a loop over a slice vectorises 4 wide (SSE2). An
//! element-wise loop whose arithmetic is only IEEE adds, multiplies, divides, square roots, min /
//! max and bit operations (no fused multiply-add: Rust never contracts) gives exactly the same
//! result per element at any vector width, so [`widened!`] compiles its body three times —
//! baseline, AVX2 and AVX-512F — and runs the widest the CPU has. Measured on the ELU of the
//! vision student's PointNets and on Adam: docs/benchmarks.md, "Diffusion denoiser and vision
//! student".

use std::sync::atomic::{AtomicU8, Ordering};

/// The vector level [`widened!`] functions run at.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Level {
    /// Baseline (SSE2 on x86-64; whatever the target has elsewhere).
    Base,
    /// AVX2, 8 lanes of `f32`.
    Avx2,
    /// AVX-512F, 16 lanes of `f32`.
    Avx512,
}

/// 0: not detected yet, else `1 + Level as u8`.
static LEVEL: AtomicU8 = AtomicU8::new(0);

/// This CPU's level, detected once.
pub(crate) fn level() -> Level {
    match LEVEL.load(Ordering::Relaxed) {
        1 => Level::Base,
        2 => Level::Avx2,
        3 => Level::Avx512,
        _ => {
            let l = detect();
            LEVEL.store(1 + l as u8, Ordering::Relaxed);
            l
        }
    }
}

fn detect() -> Level {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f") {
            return Level::Avx512;
        }
        if std::arch::is_x86_feature_detected!("avx2") {
            return Level::Avx2;
        }
    }
    Level::Base
}

/// `widened! { /// doc  pub(crate) fn name(a: A, b: B) { body } }` defines `name`, which runs `body`
/// compiled for AVX-512F or AVX2 when [`level`] says so and as written otherwise, and `name_base`,
/// the baseline build of the same body (for the tests that compare the two bit for bit). The body
/// returns nothing and must be element-wise in the sense of the module doc.
macro_rules! widened {
    ($(#[$m:meta])* $vis:vis fn $name:ident / $base:ident ($($arg:ident: $ty:ty),* $(,)?) $body:block) => {
        $(#[$m])*
        $vis fn $name($($arg: $ty),*) {
            #[cfg(target_arch = "x86_64")]
            {
                /// # Safety
                /// The CPU must have AVX-512F (checked by `level`).
                #[target_feature(enable = "avx512f")]
                unsafe fn avx512($($arg: $ty),*) {
                    $base($($arg),*)
                }
                /// # Safety
                /// The CPU must have AVX2 (checked by `level`).
                #[target_feature(enable = "avx2")]
                unsafe fn avx2($($arg: $ty),*) {
                    $base($($arg),*)
                }
                match $crate::nn::wide::level() {
                    // SAFETY: `level` reported the feature.
                    $crate::nn::wide::Level::Avx512 => return unsafe { avx512($($arg),*) },
                    // SAFETY: as above.
                    $crate::nn::wide::Level::Avx2 => return unsafe { avx2($($arg),*) },
                    $crate::nn::wide::Level::Base => {}
                }
            }
            $base($($arg),*)
        }

        /// The baseline build of the function above (the same bits).
        #[inline(always)]
        $vis fn $base($($arg: $ty),*) $body
    };
}
pub(crate) use widened;
