//! CPU feature detection without `std` (CPUID + XGETBV on x86_64).

/// SIMD features relevant to the kernels, each already combined with OS support (XCR0).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct CpuFeatures {
    /// AVX2 usable.
    pub avx2: bool,
    /// AVX-512F + AVX-512BW + AVX-512 VNNI usable.
    pub avx512vnni: bool,
}

impl CpuFeatures {
    /// Query the CPU. On non-x86_64 targets every flag is false.
    ///
    /// The cargo features `kernel-cap-portable` and `kernel-cap-avx2` hide what the CPU has
    /// beyond that level, so a test run (or a deployment) on any machine can pin the kernels
    /// that [`Kernel::verify`](crate::Kernel::verify) and
    /// [`VerifiedKernel::best`](crate::VerifiedKernel::best) accept.
    #[must_use]
    pub fn detect() -> CpuFeatures {
        CpuFeatures::detect_hardware().capped()
    }

    /// What the CPU and OS support, ignoring the `kernel-cap-*` features.
    #[must_use]
    pub fn detect_hardware() -> CpuFeatures {
        #[cfg(target_arch = "x86_64")]
        {
            detect_x86_64()
        }
        #[cfg(not(target_arch = "x86_64"))]
        {
            CpuFeatures::default()
        }
    }

    /// `self` limited by the `kernel-cap-*` cargo features (unchanged without them).
    #[must_use]
    const fn capped(self) -> CpuFeatures {
        if cfg!(feature = "kernel-cap-portable") {
            CpuFeatures {
                avx2: false,
                avx512vnni: false,
            }
        } else if cfg!(feature = "kernel-cap-avx2") {
            CpuFeatures {
                avx2: self.avx2,
                avx512vnni: false,
            }
        } else {
            self
        }
    }
}

#[cfg(target_arch = "x86_64")]
fn detect_x86_64() -> CpuFeatures {
    use core::arch::x86_64::{__cpuid, __cpuid_count};
    #[allow(unused_unsafe)]
    // SAFETY: CPUID exists on every x86_64 CPU.
    let max_leaf = unsafe { __cpuid(0) }.eax;
    if max_leaf < 7 {
        return CpuFeatures::default();
    }
    #[allow(unused_unsafe)]
    // SAFETY: as above; leaf 1 is below max_leaf.
    let l1 = unsafe { __cpuid(1) };
    let osxsave = l1.ecx & (1 << 27) != 0;
    let avx = l1.ecx & (1 << 28) != 0;
    if !(osxsave && avx) {
        return CpuFeatures::default();
    }
    let xcr0 = xgetbv0();
    // XMM and YMM state (bits 1, 2); opmask, ZMM_Hi256, Hi16_ZMM state (bits 5, 6, 7).
    let os_avx = xcr0 & 0b110 == 0b110;
    let os_avx512 = os_avx && xcr0 & 0b1110_0000 == 0b1110_0000;
    #[allow(unused_unsafe)]
    // SAFETY: as above; leaf 7 is at most max_leaf.
    let l7 = unsafe { __cpuid_count(7, 0) };
    let avx2 = l7.ebx & (1 << 5) != 0;
    let avx512f = l7.ebx & (1 << 16) != 0;
    let avx512bw = l7.ebx & (1 << 30) != 0;
    let vnni = l7.ecx & (1 << 11) != 0;
    CpuFeatures {
        avx2: os_avx && avx2,
        avx512vnni: os_avx512 && avx512f && avx512bw && vnni,
    }
}

#[cfg(target_arch = "x86_64")]
fn xgetbv0() -> u64 {
    let (lo, hi): (u32, u32);
    // SAFETY: only called after CPUID reported OSXSAVE, so XGETBV with ECX = 0 is defined; it
    // reads a register and touches no memory.
    unsafe {
        core::arch::asm!("xgetbv", in("ecx") 0u32, out("eax") lo, out("edx") hi,
            options(nomem, nostack, preserves_flags));
    }
    (u64::from(hi) << 32) | u64::from(lo)
}
