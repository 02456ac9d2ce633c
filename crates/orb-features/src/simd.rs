//! The crate's one home for CPU-specific code: which instruction set a kernel may use, chosen at
//! run time.
//!
//! Kernels are written once, as plain Rust loops the compiler vectorizes; `multiversion!`
//! compiles such a kernel twice, for the baseline target and with AVX2 enabled, and calls the
//! AVX2 copy on processors that have it. Both copies are the same integer and (uncontracted)
//! `f32` arithmetic, so their results are identical bit for bit; [`force_portable`] switches the
//! AVX2 copies off so that tests and benches can compare the two.

use std::sync::atomic::{AtomicBool, Ordering};

static PORTABLE: AtomicBool = AtomicBool::new(false);

/// Makes every kernel run its baseline copy (`true`) or, the default, the fastest copy the
/// processor supports (`false`). Results do not depend on it; speed does. Process-wide.
pub fn force_portable(on: bool) {
    PORTABLE.store(on, Ordering::Relaxed);
}

/// Whether the AVX2 copies of the kernels run on this processor (and are not switched off).
pub fn avx2_in_use() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        !PORTABLE.load(Ordering::Relaxed) && std::arch::is_x86_feature_detected!("avx2")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// Defines a free function whose body is compiled twice — for the baseline target and with AVX2
/// enabled — and runs the AVX2 copy where [`avx2_in_use`] says so. The body must be safe code;
/// arguments are plain `name: Type` pairs. A second block after `avx2` replaces the body in the
/// AVX2 copy, for kernels written with `std::arch` intrinsics (safe there: the copy has the
/// features they need); it must compute what the first block computes, bit for bit.
///
/// Only what is inlined into the body gets the AVX2 copy's instructions: a helper closure the
/// compiler keeps out of line, or a function called without `#[inline(always)]`, runs its
/// baseline code. Helpers of kernels are therefore `#[inline(always)]` functions.
macro_rules! multiversion {
    ($(#[$attr:meta])* $vis:vis fn $name:ident($($arg:ident: $ty:ty),* $(,)?) $(-> $ret:ty)? $body:block) => {
        $crate::simd::multiversion! {
            $(#[$attr])* $vis fn $name($($arg: $ty),*) $(-> $ret)? $body avx2 {
                portable($($arg),*)
            }
        }
    };
    ($(#[$attr:meta])* $vis:vis fn $name:ident($($arg:ident: $ty:ty),* $(,)?) $(-> $ret:ty)? $body:block
        avx2 $avx2_body:block) => {
        $(#[$attr])*
        $vis fn $name($($arg: $ty),*) $(-> $ret)? {
            #[inline(always)]
            fn portable($($arg: $ty),*) $(-> $ret)? $body
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx2")]
                fn avx2($($arg: $ty),*) $(-> $ret)? $avx2_body
                if $crate::simd::avx2_in_use() {
                    // SAFETY: `avx2` is safe code compiled with AVX2 enabled; it is called only
                    // after `avx2_in_use` has detected AVX2 on the running processor.
                    #[allow(unsafe_code)]
                    return unsafe { avx2($($arg),*) };
                }
            }
            portable($($arg),*)
        }
    };
}
pub(crate) use multiversion;
