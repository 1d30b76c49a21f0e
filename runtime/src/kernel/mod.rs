//! Int8 × int8 → int32 dot-product kernels, selected at run time.
//!
//! All kernels compute exact integer sums, so they are bit-identical by construction; the test
//! suite checks it against [`crate::reference::forward_quantised`].

mod cpu_features;
mod portable;
#[cfg(target_arch = "x86_64")]
mod x86_avx2;
#[cfg(target_arch = "x86_64")]
mod x86_avx512;

pub use cpu_features::CpuFeatures;

/// A dot-product kernel implementation.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum Kernel {
    /// Plain Rust loops; runs everywhere.
    Portable,
    /// x86_64 AVX2: `vpsignb` + `vpmaddubsw` + `vpmaddwd`, 32 MACs per step, one row group
    /// (8 outputs) at a time.
    Avx2,
    /// x86_64 AVX-512BW + VNNI: masked negate + `vpdpbusd`, 64 MACs per step, one row group
    /// (8 outputs) at a time.
    Avx512Vnni,
}

impl Kernel {
    /// Every kernel, fastest last.
    pub const ALL: [Kernel; 3] = [Kernel::Portable, Kernel::Avx2, Kernel::Avx512Vnni];

    /// Whether `features` allow this kernel.
    #[must_use]
    pub const fn supported_by(self, features: CpuFeatures) -> bool {
        match self {
            Kernel::Portable => true,
            Kernel::Avx2 => features.avx2,
            Kernel::Avx512Vnni => features.avx512vnni,
        }
    }

    /// Check this CPU (CPUID, a few hundred cycles: call at configuration time, not per tick).
    ///
    /// # Errors
    /// Hands `self` back when the CPU or OS does not support it.
    pub fn verify(self) -> Result<VerifiedKernel, Kernel> {
        if self.supported_by(CpuFeatures::detect()) {
            Ok(VerifiedKernel(self))
        } else {
            Err(self)
        }
    }

    /// Stable numeric code (used by the C ABI): 0 portable, 1 AVX2, 2 AVX-512 VNNI.
    #[must_use]
    pub const fn code(self) -> u32 {
        match self {
            Kernel::Portable => 0,
            Kernel::Avx2 => 1,
            Kernel::Avx512Vnni => 2,
        }
    }

    /// Inverse of [`Kernel::code`].
    #[must_use]
    pub const fn from_code(code: u32) -> Option<Kernel> {
        match code {
            0 => Some(Kernel::Portable),
            1 => Some(Kernel::Avx2),
            2 => Some(Kernel::Avx512Vnni),
            _ => None,
        }
    }
}

/// What follows a dense layer's dot products, as the blob stores it: per output `o`,
/// `out[o] = clamp(requant(acc[o] + bias[o]), lo, hi)` with the requantisation
/// `(multiplier[o], shift[o])` of [`Requant::apply_clamped`](crate::Requant::apply_clamped).
/// [`LayerView::epilogue`](crate::blob::LayerView::epilogue) gives a layer's.
#[derive(Clone, Copy, Debug)]
pub struct Epilogue<'a> {
    /// Little-endian int32 biases, 4 bytes per output.
    pub bias: &'a [u8],
    /// Little-endian int32 multipliers in `[0, 2^31)`, 4 bytes per output.
    pub multiplier: &'a [u8],
    /// Shifts in `1..=62`, one byte per output.
    pub shift: &'a [u8],
    /// Lower clamp bound.
    pub lo: i32,
    /// Upper clamp bound (`lo ≤ hi`).
    pub hi: i32,
}

impl<'a> Epilogue<'a> {
    /// Whether the arrays hold at least `n` outputs.
    #[must_use]
    pub fn covers(&self, n: usize) -> bool {
        self.bias.len() >= 4 * n && self.multiplier.len() >= 4 * n && self.shift.len() >= n
    }

    /// The entries from output `first` on (panics unless `covers(first)`).
    #[cfg_attr(not(target_arch = "x86_64"), allow(dead_code))]
    fn starting_at(&self, first: usize) -> Epilogue<'a> {
        Epilogue {
            bias: &self.bias[4 * first..],
            multiplier: &self.multiplier[4 * first..],
            shift: &self.shift[first..],
            ..*self
        }
    }
}

/// A [`Kernel`] known to run on this CPU. Only [`Kernel::verify`], [`VerifiedKernel::best`] and
/// [`VerifiedKernel::PORTABLE`] create one, which is what makes the SIMD dispatch sound.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct VerifiedKernel(Kernel);

impl VerifiedKernel {
    /// The portable kernel (always available).
    pub const PORTABLE: VerifiedKernel = VerifiedKernel(Kernel::Portable);

    /// Fastest kernel this CPU supports.
    #[must_use]
    pub fn best() -> VerifiedKernel {
        let f = CpuFeatures::detect();
        let mut best = Kernel::Portable;
        for k in Kernel::ALL {
            if k.supported_by(f) {
                best = k;
            }
        }
        VerifiedKernel(best)
    }

    /// The kernel.
    #[must_use]
    pub const fn kernel(self) -> Kernel {
        self.0
    }

    /// `out[o] = Σ_{i < n_in} W[o][i] · x[i]` for `o < out.len()`, with weights and activations
    /// as int8 (weights passed as their raw bytes) and `W[o][i]` stored at
    /// `w[weight_index(n_in, out.len(), o, i)]`: the blob's layout of `out.len()` rows of
    /// [`row_len`](crate::blob::row_len)`(n_in)` bytes in groups of
    /// [`ROW_GROUP`](crate::blob::ROW_GROUP) interleaved rows ([`crate::blob::weight_index`]).
    ///
    /// Requires `1 ≤ n_in ≤ 4096` (then no sum can overflow), `w.len() ≥ out.len() · row_len`,
    /// `x.len() ≥ row_stride(n_in)` (the kernels load whole 64-byte pieces of `x`; what it holds
    /// from `x[n_in]` on does not matter), zero padding bytes and no weight equal to -128. Panics if the lengths are wrong (never reached from the controller, which checks
    /// them at load).
    #[inline]
    pub fn dot_rows(self, w: &[u8], n_in: usize, x: &[i8], out: &mut [i32]) {
        let len = crate::blob::row_len(n_in);
        assert!(
            (1..=crate::blob::MAX_DIM).contains(&n_in)
                && w.len() >= out.len() * len
                && x.len() >= crate::blob::row_stride(n_in),
            "dot_rows: bad shapes"
        );
        // Exactly the rows' bytes: the group layout depends on the number of rows.
        let w = &w[..out.len() * len];
        match self.0 {
            Kernel::Portable => portable::dot_rows(w, n_in, x, out),
            #[cfg(target_arch = "x86_64")]
            // SAFETY: a VerifiedKernel(Avx2) exists only if CPUID reported AVX2 with OS support,
            // and the shape assert above is the kernel's bounds precondition.
            Kernel::Avx2 => unsafe { x86_avx2::dense(w, n_in, x, None, out) },
            #[cfg(target_arch = "x86_64")]
            // SAFETY: as above, for AVX-512F/BW/VNNI with ZMM state enabled by the OS.
            Kernel::Avx512Vnni => unsafe { x86_avx512::dense(w, n_in, x, None, out) },
            #[cfg(not(target_arch = "x86_64"))]
            _ => portable::dot_rows(w, n_in, x, out),
        }
    }

    /// [`Self::dot_rows`] for two inputs at once: `out0 = W · x0` and `out1 = W · x1`, bit for bit
    /// the two calls (exact integer sums); the AVX-512 VNNI kernel loads each weight piece once
    /// for both. Same requirements (and panics), with `out1.len() == out0.len()`.
    #[inline]
    pub fn dot_rows2(
        self,
        w: &[u8],
        n_in: usize,
        x0: &[i8],
        x1: &[i8],
        out0: &mut [i32],
        out1: &mut [i32],
    ) {
        let len = crate::blob::row_len(n_in);
        assert!(
            (1..=crate::blob::MAX_DIM).contains(&n_in)
                && w.len() >= out0.len() * len
                && out1.len() == out0.len()
                && x0.len() >= crate::blob::row_stride(n_in)
                && x1.len() >= crate::blob::row_stride(n_in),
            "dot_rows2: bad shapes"
        );
        match self.0 {
            #[cfg(target_arch = "x86_64")]
            // SAFETY: a VerifiedKernel(Avx512Vnni) exists only if CPUID reported AVX-512F/BW/VNNI
            // with ZMM state enabled by the OS, and the shape assert above is the kernel's bounds
            // precondition (with `w` cut to exactly the rows).
            Kernel::Avx512Vnni => unsafe {
                x86_avx512::dot_rows2(&w[..out0.len() * len], n_in, x0, x1, out0, out1)
            },
            _ => {
                self.dot_rows(w, n_in, x0, out0);
                self.dot_rows(w, n_in, x1, out1);
            }
        }
    }

    /// A whole dense layer before its LUT: [`Self::dot_rows`] followed by [`Self::requantise`]
    /// with `epilogue`, the requantisation of each row group done by the SIMD kernels right after
    /// its dot products, so the bias and requantisation entries are read while the weights
    /// stream in.
    ///
    /// Same requirements (and panics) as the two calls it fuses.
    #[inline]
    pub fn dense(self, w: &[u8], n_in: usize, x: &[i8], epilogue: &Epilogue<'_>, out: &mut [i32]) {
        let len = crate::blob::row_len(n_in);
        assert!(
            (1..=crate::blob::MAX_DIM).contains(&n_in)
                && w.len() >= out.len() * len
                && x.len() >= crate::blob::row_stride(n_in)
                && epilogue.covers(out.len()),
            "dense: bad shapes"
        );
        let w = &w[..out.len() * len];
        match self.0 {
            Kernel::Portable => {
                portable::dot_rows(w, n_in, x, out);
                portable::requantise(out, epilogue);
            }
            #[cfg(target_arch = "x86_64")]
            // SAFETY: a VerifiedKernel(Avx2) exists only if CPUID reported AVX2 with OS support,
            // and the shape assert above is the kernel's bounds precondition.
            Kernel::Avx2 => unsafe { x86_avx2::dense(w, n_in, x, Some(epilogue), out) },
            #[cfg(target_arch = "x86_64")]
            // SAFETY: as above, for AVX-512F/BW/VNNI with ZMM state enabled by the OS.
            Kernel::Avx512Vnni => unsafe { x86_avx512::dense(w, n_in, x, Some(epilogue), out) },
            #[cfg(not(target_arch = "x86_64"))]
            _ => {
                portable::dot_rows(w, n_in, x, out);
                portable::requantise(out, epilogue);
            }
        }
    }

    /// Layer epilogue in place: `acc[o] = clamp(requant[o](acc[o] + bias[o]), lo, hi)` with the
    /// entries of `epilogue` ([`crate::blob::LayerView::epilogue`]); exactly
    /// [`Requant::apply_clamped`](crate::Requant::apply_clamped) after a wrapping add.
    ///
    /// Requires `epilogue` to cover `acc.len()` outputs ([`Epilogue::covers`]), multipliers in
    /// `[0, 2^31)`, shifts in `1..=62` (what [`crate::PolicyBlob::parse`] checks) and `lo ≤ hi`.
    /// Panics if the lengths are wrong (never reached from the controller).
    #[inline]
    pub fn requantise(self, acc: &mut [i32], epilogue: &Epilogue<'_>) {
        assert!(epilogue.covers(acc.len()), "requantise: bad shapes");
        match self.0 {
            Kernel::Portable => portable::requantise(acc, epilogue),
            #[cfg(target_arch = "x86_64")]
            // SAFETY: a VerifiedKernel(Avx2) exists only if CPUID reported AVX2 with OS support,
            // and the shape assert above is the kernel's bounds precondition.
            Kernel::Avx2 => unsafe { x86_avx2::requantise(acc, epilogue) },
            #[cfg(target_arch = "x86_64")]
            // SAFETY: as above, for AVX-512F/BW/VNNI with ZMM state enabled by the OS.
            Kernel::Avx512Vnni => unsafe { x86_avx512::requantise(acc, epilogue) },
            #[cfg(not(target_arch = "x86_64"))]
            _ => portable::requantise(acc, epilogue),
        }
    }
}
