//! The fuzz harness, briefly: every parser that reads outside data survives a few thousand mutated
//! real inputs, and the canaries — code as it was before a fix — are caught, which shows the
//! mutator reaches the inputs that once panicked. The long campaign (over ten million inputs) is
//! `cargo bench --bench fuzz_parsers`; see README, "Fuzzing".

#![allow(clippy::unwrap_used)]

#[path = "support/fuzz.rs"]
mod fuzz;

#[test]
fn parsers_survive_mutated_real_inputs() {
    let findings = fuzz::quietly(|| fuzz::targets().iter().map(|t| fuzz::campaign(t, 3_000, 7)).collect::<Vec<_>>());
    for f in &findings {
        assert!(f.inputs > 3_000, "{}: its seeds ran too", f.target);
        assert_eq!(f.panics, 0, "{}: {} panic(s); first: {:?}", f.target, f.panics, f.first);
    }
}

#[test]
fn the_mutator_finds_the_bugs_it_was_built_for() {
    for canary in fuzz::canaries() {
        let f = fuzz::quietly(|| fuzz::campaign(&canary, 3_000, 7));
        assert!(f.panics > 0, "{}: no panic in {} inputs", f.target, f.inputs);
    }
}
