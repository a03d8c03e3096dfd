//! The fuzz harness in the ordinary test run: a few thousand seeded cases over
//! demo, stroke, drawing (SVG, JSON), config and sweep files, `--dynamics`
//! strings, model bytes (ICRL and MAML), re-sealed graphs beyond the contract, the gate's `eval.json` and data set,
//! `icrl-run` / `icrl-env` command lines, nested SVG, cut `metrics.jsonl`,
//! damaged checkpoints, unbounded files and racing writers of a run folder,
//! with no panic, no broken promise, no damaged model
//! accepted, every target reaching both its accepting and its refusing path,
//! and the sealed mutants refused by the seal. The long run is `icrl-fuzz` (docs/HARDENING.md).

use std::path::Path;
use std::sync::Arc;

use icrl_tests::fuzz::{run, Cause, Corpus, Outcome, Target};

#[test]
fn seeded_mutants_of_every_input_never_panic_and_damaged_models_are_refused() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let corpus = Arc::new(Corpus::load(&root).unwrap());
    let tally = run(corpus, 2026, 0, 3000, 2, Arc::new(|| {}), None);
    assert_eq!(tally.cases, 3000);
    assert!(tally.failures.is_empty(), "failing cases (seed 2026): {:?}", tally.failures);
    for t in Target::ALL {
        let (n, accepted, refused) = tally.per_target.get(&t).copied().unwrap_or_default();
        assert!(n > 0, "no case fed {t:?}");
        // The rare targets (a tract plan or a process per case) see both
        // outcomes in their own test below.
        if matches!(t, Target::DataSet | Target::Cli) {
            continue;
        }
        // Every target sees both outcomes, or its mutants are not reaching the
        // checks (refusals) or the code behind them (acceptances). A sealed
        // file accepts no mutant; the few unsealed-model cases need not include
        // a refusal.
        // The racing writers have nothing to refuse: a case passes unless
        // two held the lock at once.
        if !matches!(t, Target::UnsealedModel | Target::ConcurrentWriters) {
            assert!(refused > 0, "{t:?}: no mutant was refused");
        }
        let by = |c: Cause| tally.causes.get(&(t, c)).copied().unwrap_or(0);
        if t.is_sealed() {
            assert_eq!(accepted, 0, "{t:?}: {n} mutants, {accepted} accepted");
            // The seal refuses them, before tract parses anything, except a
            // mutant that lost both its marker and its digest (a cut at the
            // front and at the end): that is an unsealed file, which tract
            // must then refuse (or `--require-seal` does). Never the
            // project's validation: nothing damaged gets that far.
            assert!(
                by(Cause::Seal) * 100 >= refused * 99,
                "{t:?}: {refused} refused, {} by the seal",
                by(Cause::Seal)
            );
            assert_eq!(by(Cause::Validation), 0, "{t:?}: a damaged file reached validation");
        } else {
            assert!(accepted > 0, "{t:?}: no mutant was accepted: the accepting path is never run");
        }
        // tract sees graphs only through the model targets and the data set
        // it replays (a damaged tensor file is tract's protobuf to refuse).
        if !matches!(
            t,
            Target::SealedModel
                | Target::SealedMaml
                | Target::UnsealedModel
                | Target::ResealedGraph
                | Target::DataSet
        ) {
            assert_eq!(by(Cause::Tract), 0, "{t:?} reached tract");
        }
    }
}

#[test]
fn the_gates_data_set_and_the_command_lines_reach_both_paths() {
    use rand::SeedableRng;
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let corpus = Corpus::load(&root).unwrap();
    for (target, cases) in [(Target::DataSet, 40), (Target::Cli, 60)] {
        let (mut accepted, mut refused) = (0, 0);
        for i in 0..cases {
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(100 + i);
            let outcome = icrl_tests::fuzz::run_target(&corpus, target, &mut rng);
            assert!(!outcome.is_failure(), "{target:?} case {i}: {outcome:?}");
            match outcome {
                Outcome::Accepted => accepted += 1,
                _ => refused += 1,
            }
        }
        assert!(accepted > 0 && refused > 0, "{target:?}: {accepted} accepted, {refused} refused");
    }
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
