//! Runtime dispatch of the operator kernels to the vector unit of the machine.
//!
//! The workspace builds for x86-64-v3 (`.cargo/config.toml`: AVX2 and FMA available to the
//! compiler, which never fuses a multiply and an add on its own) or, with
//! `RUSTFLAGS="-C target-cpu=x86-64"`, for the baseline (SSE2). A [`Kernel`] is
//! written once, generic over its multiply-add ([`Arith`]), on fixed-width lane arrays
//! (`[f64; 8]`) that LLVM vectorises; [`run`] executes it compiled for AVX-512 + FMA or
//! AVX2 + FMA when the CPU has them (one cached feature check per call), else with separate
//! multiply and add on the baseline. Which path runs depends only on the machine, so the
//! same inputs give the same bits on a given machine; the FMA and the baseline paths differ
//! by round-off. Every function a kernel calls must be `#[inline(always)]`, so that it is
//! compiled inside the target-feature function; call [`run`] inside each rayon task (the
//! features do not cross the thread-pool boundary).

/// `a·b + c`, fused or not.
pub(crate) trait Arith {
    fn madd(a: f64, b: f64, c: f64) -> f64;
}

/// One rounding (the FMA instruction; only used where the CPU has it).
pub(crate) struct Fused;
impl Arith for Fused {
    #[inline(always)]
    fn madd(a: f64, b: f64, c: f64) -> f64 {
        a.mul_add(b, c)
    }
}

/// Two roundings: multiply, then add.
pub(crate) struct Separate;
impl Arith for Separate {
    #[inline(always)]
    fn madd(a: f64, b: f64, c: f64) -> f64 {
        a * b + c
    }
}

/// A computation to be compiled for each instruction set.
pub(crate) trait Kernel {
    type Out;
    fn run<A: Arith>(self) -> Self::Out;
}

/// Run `k` on the widest vector unit available.
#[inline]
pub(crate) fn run<K: Kernel>(k: K) -> K::Out {
    #[cfg(target_arch = "x86_64")]
    {
        if is_x86_feature_detected!("avx512f") && is_x86_feature_detected!("fma") {
            // SAFETY: the CPU has the features the function is compiled for.
            return unsafe { run_avx512(k) };
        }
        if is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma") {
            // SAFETY: as above.
            return unsafe { run_avx2(k) };
        }
    }
    k.run::<Separate>()
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx2,fma")]
unsafe fn run_avx512<K: Kernel>(k: K) -> K::Out {
    k.run::<Fused>()
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn run_avx2<K: Kernel>(k: K) -> K::Out {
    k.run::<Fused>()
}
