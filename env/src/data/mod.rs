//! Where drawings come from: Omniglot (its archives behind the `omniglot`
//! feature), seeded synthetic glyphs, stroke files, a user's own drawing, the
//! corpus and its splits and the demo file format.

pub mod corpus;
pub mod demo_file;
pub mod omniglot;
#[cfg(feature = "omniglot")]
pub mod omniglot_archives;
pub mod stroke_file;
pub mod synthetic;
pub mod user_drawing;
