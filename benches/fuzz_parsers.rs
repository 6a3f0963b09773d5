//! The fuzz campaign: mutated real inputs against every parser that reads outside data (see
//! `tests/support/fuzz.rs`), on all cores, with a count of inputs and panics per target.
//!
//! ```sh
//! cargo bench --bench fuzz_parsers                    # 10 million inputs in all
//! cargo bench --bench fuzz_parsers -- --inputs 50000000 --seed 3
//! cargo bench --bench fuzz_parsers -- --canaries      # the pre-fix code, which must be caught
//! ```
//! Exit status 1 when any target panicked (the first input and message are printed).

#![allow(clippy::unwrap_used, missing_docs)]

#[path = "../tests/support/fuzz.rs"]
mod fuzz;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let value = |flag: &str| args.iter().position(|a| a == flag).and_then(|i| args.get(i + 1)).and_then(|v| v.parse::<u64>().ok());
    let total = value("--inputs").unwrap_or(10_000_000);
    let seed = value("--seed").unwrap_or(1);
    let targets = if args.iter().any(|a| a == "--canaries") { fuzz::canaries() } else { fuzz::targets() };
    let threads = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(2) as u64;
    let per_target = total / targets.len() as u64;
    let per_thread = per_target / threads;
    println!("fuzzing {} targets, {per_target} inputs each on {threads} threads (seed {seed})", targets.len());
    let started = std::time::Instant::now();
    let mut any = false;
    let mut sum = 0;
    fuzz::quietly(|| {
        for t in &targets {
            let findings: Vec<fuzz::Finding> = std::thread::scope(|s| {
                let handles: Vec<_> =
                    (0..threads).map(|k| s.spawn(move || fuzz::campaign(t, per_thread, seed.wrapping_mul(1_000_003).wrapping_add(k)))).collect();
                handles.into_iter().map(|h| h.join().unwrap()).collect()
            });
            let inputs: u64 = findings.iter().map(|f| f.inputs).sum();
            let panics: u64 = findings.iter().map(|f| f.panics).sum();
            let secs = findings.iter().map(|f| f.elapsed.as_secs_f64()).fold(0.0, f64::max);
            sum += inputs;
            println!("{:<36} {:>11} inputs {:>9.0}/s  {:>6} panics", t.name, inputs, inputs as f64 / secs.max(1e-9), panics);
            if let Some((input, msg)) = findings.iter().find_map(|f| f.first.clone()) {
                any = true;
                println!("  first: {msg}\n  input: {input:?}");
            }
        }
    });
    println!("{sum} inputs in {:.1} s; {}", started.elapsed().as_secs_f64(), if any { "PANICS FOUND" } else { "no panic" });
    std::process::exit(i32::from(any));
}
