//! What the trainer reads: the pretraining sequences (demonstrations, trials,
//! attempts), the pretext batches and the action history.

pub mod data_section;
pub mod history;
pub mod pretext;
pub mod probe_teacher;
pub mod sequence;
