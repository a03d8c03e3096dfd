//! What the trainer reads: the pretraining sequences (demonstrations, trials,
//! attempts, and which of them precede the trial), the probing teacher and the
//! pretext batches.

pub mod context;
pub mod data_section;
pub mod pretext;
pub mod probe_teacher;
pub mod sequence;
