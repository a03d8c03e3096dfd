//! The progress bar of the training stages (with rate and ETA).

/// A progress bar over `steps` optimiser steps with rate and ETA (hidden
/// without `progress`); `label` goes first.
pub(crate) fn step_bar(progress: bool, steps: usize, label: &str) -> indicatif::ProgressBar {
    let bar = if progress {
        indicatif::ProgressBar::new(steps as u64)
    } else {
        indicatif::ProgressBar::hidden()
    };
    let template = format!("{label}{{bar:30}} {{pos}}/{{len}} steps  {{msg}}  [{{elapsed_precise}} < {{eta_precise}}, {{per_sec}}]");
    bar.set_style(indicatif::ProgressStyle::with_template(&template).expect("valid template"));
    bar
}
