//! Logging shim: plan8's library code logs through these macros, and they go to `defmt` on
//! targets (feature `defmt`), to `log` on the host (feature `std`), or nowhere. Modelled on
//! embassy's `fmt.rs`, but exported ([`log_debug!`](crate::log_debug), [`log_info!`](crate::log_info),
//! [`log_warn!`](crate::log_warn)) so that the planner node in `plan8-firmware-host` logs
//! through the same choice: the features of `plan8-core` pick the logger, whichever crate calls.
//!
//! Write the format string in the subset both loggers take: `{}` and `{:?}` placeholders with
//! plain arguments. Never used in hot loops.
#![allow(unused_macros)]

#[cfg(all(feature = "defmt", feature = "std"))]
compile_error!("features `defmt` and `std` select different loggers; enable at most one");

/// The loggers the exported macros expand to (not an API).
#[doc(hidden)]
pub mod __private {
    #[cfg(feature = "defmt")]
    pub use defmt;
    #[cfg(feature = "std")]
    pub use log;
}

/// Logs at debug level through `log` (feature `std`).
#[cfg(feature = "std")]
#[macro_export]
macro_rules! log_debug {
    ($($arg:tt)*) => { $crate::fmt::__private::log::debug!($($arg)*) };
}
/// Logs at info level through `log` (feature `std`).
#[cfg(feature = "std")]
#[macro_export]
macro_rules! log_info {
    ($($arg:tt)*) => { $crate::fmt::__private::log::info!($($arg)*) };
}
/// Logs at warn level through `log` (feature `std`).
#[cfg(feature = "std")]
#[macro_export]
macro_rules! log_warn {
    ($($arg:tt)*) => { $crate::fmt::__private::log::warn!($($arg)*) };
}

/// Logs at debug level through `defmt` (feature `defmt`).
#[cfg(feature = "defmt")]
#[macro_export]
macro_rules! log_debug {
    ($($arg:tt)*) => { $crate::fmt::__private::defmt::debug!($($arg)*) };
}
/// Logs at info level through `defmt` (feature `defmt`).
#[cfg(feature = "defmt")]
#[macro_export]
macro_rules! log_info {
    ($($arg:tt)*) => { $crate::fmt::__private::defmt::info!($($arg)*) };
}
/// Logs at warn level through `defmt` (feature `defmt`).
#[cfg(feature = "defmt")]
#[macro_export]
macro_rules! log_warn {
    ($($arg:tt)*) => { $crate::fmt::__private::defmt::warn!($($arg)*) };
}

/// Logs nowhere (neither `std` nor `defmt`); the arguments are still evaluated by reference,
/// so code compiles the same with and without a logger.
#[cfg(not(any(feature = "std", feature = "defmt")))]
#[macro_export]
macro_rules! log_debug {
    ($fmt:literal $(, $arg:expr)* $(,)?) => {{ $( let _ = &$arg; )* }};
}
/// Logs nowhere (neither `std` nor `defmt`).
#[cfg(not(any(feature = "std", feature = "defmt")))]
#[macro_export]
macro_rules! log_info {
    ($fmt:literal $(, $arg:expr)* $(,)?) => {{ $( let _ = &$arg; )* }};
}
/// Logs nowhere (neither `std` nor `defmt`).
#[cfg(not(any(feature = "std", feature = "defmt")))]
#[macro_export]
macro_rules! log_warn {
    ($fmt:literal $(, $arg:expr)* $(,)?) => {{ $( let _ = &$arg; )* }};
}
