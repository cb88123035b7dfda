//! Cross-crate and cross-backend tests of isotruss live in `tests/`; this library only
//! holds shared helpers.

/// Construct a registered backend, panicking with the registry's message in tests.
pub fn make(name: &str) -> Box<dyn solvers::truss_opt::NlpSolver> {
    match solvers::backend(name) {
        Ok(b) => b,
        Err(e) => panic!("{e}"),
    }
}

/// Conformance scenarios from the suite's own strategy (up to two failed rollers) with the
/// fixed seed `[14; 32]`: the first `count` that `keep` accepts, drawing at most `max_draws`
/// (so a rare `keep` cannot loop forever). The same seed gives the same list on every run.
pub fn fixed_draw(
    count: usize,
    max_draws: usize,
    keep: impl Fn(&solvers::conformance::Scenario) -> bool,
) -> Vec<solvers::conformance::Scenario> {
    use proptest::strategy::{Strategy, ValueTree};
    use proptest::test_runner::{Config, RngAlgorithm, TestRng, TestRunner};
    let mut runner = TestRunner::new_with_rng(
        Config::default(),
        TestRng::from_seed(RngAlgorithm::ChaCha, &[14; 32]),
    );
    let strategy = solvers::conformance::scenarios(2);
    let (mut out, mut drawn) = (Vec::new(), 0);
    while out.len() < count && drawn < max_draws {
        if let Ok(tree) = strategy.new_tree(&mut runner) {
            drawn += 1;
            let s = tree.current();
            if keep(&s) {
                out.push(s);
            }
        }
    }
    out
}
