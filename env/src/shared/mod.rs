//! Helpers the binaries share: atomic file writes, bounded reads, file locks, plots,
//! pictures and captions (behind the `plot` and `png` features).

#[cfg(feature = "png")]
pub mod caption;
pub mod io;
pub mod lock;
#[cfg(feature = "png")]
pub mod picture;
#[cfg(feature = "plot")]
pub mod plot;
