//! Helpers the binaries share: atomic file writes, file locks, the host's CPU name, plots,
//! pictures and captions (behind the `plot` and `png` features).

#[cfg(feature = "png")]
pub mod caption;
pub mod freshness;
pub mod host;
pub mod io;
pub mod lock;
#[cfg(feature = "png")]
pub mod picture;
#[cfg(feature = "plot")]
pub mod plot;
pub mod test_input;
