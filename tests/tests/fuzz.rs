//! The fuzz harness in the ordinary test run: a few thousand seeded cases over
//! demo, stroke, drawing (SVG, JSON), config and sweep files and model bytes, with no panic and no
//! damaged model accepted. The long run is `icrl-fuzz` (docs/HARDENING.md).

use std::path::Path;
use std::sync::Arc;

use icrl_tests::fuzz::{run, Corpus, Target};

#[test]
fn seeded_mutants_of_every_input_never_panic_and_damaged_models_are_refused() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let corpus = Arc::new(Corpus::load(&root).unwrap());
    let tally = run(corpus, 2026, 0, 3000, 2, Arc::new(|| {}));
    assert_eq!(tally.cases, 3000);
    assert!(tally.failures.is_empty(), "failing cases (seed 2026): {:?}", tally.failures);
    for t in Target::ALL {
        let (n, _, refused) = tally.per_target.get(&t).copied().unwrap_or_default();
        assert!(n > 0, "no case fed {t:?}");
        // Every target sees both outcomes, or its mutants are not reaching the checks.
        if t != Target::UnsealedModel {
            assert!(refused > 0, "{t:?}: no mutant was refused");
        }
    }
    let (n, accepted, _) = tally.per_target[&Target::SealedModel];
    assert_eq!(accepted, 0, "{n} sealed-model mutants, {accepted} accepted");
}

#[test]
fn a_case_is_a_function_of_its_seed_and_index() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let corpus = Corpus::load(&root).unwrap();
    for i in [0u64, 17, 999] {
        assert_eq!(
            icrl_tests::fuzz::run_case(&corpus, 5, i),
            icrl_tests::fuzz::run_case(&corpus, 5, i)
        );
    }
}
