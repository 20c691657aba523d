//! Logging shim: library code logs through these macros once, and they go to `defmt` on
//! targets (feature `defmt`), to `log` on the host (feature `std`), or nowhere.
//! Modelled on embassy's `fmt.rs`. Never used in hot loops.
#![allow(unused_macros)]

#[cfg(all(feature = "defmt", feature = "std"))]
compile_error!("features `defmt` and `std` select different loggers; enable at most one");

macro_rules! debug {
    ($($arg:tt)*) => {{
        #[cfg(feature = "defmt")]
        ::defmt::debug!($($arg)*);
        #[cfg(feature = "std")]
        ::log::debug!($($arg)*);
    }};
}

macro_rules! warn {
    ($($arg:tt)*) => {{
        #[cfg(feature = "defmt")]
        ::defmt::warn!($($arg)*);
        #[cfg(feature = "std")]
        ::log::warn!($($arg)*);
    }};
}
