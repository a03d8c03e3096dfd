//! What `icrl-run` reports beside running a policy (feature `cli`): the
//! regression gate (`check`, `bless`), MAML against ICRL (the paper's Figure
//! 8) and its figure, the gallery of written characters and the attempts
//! curve's figure. The library's face without it is the policy alone.

pub mod attempts_plot;
pub mod check;
pub mod gallery;
pub mod icrl_vs_maml;
pub mod icrl_vs_maml_plot;
