//! Development throughput: body plans per second for random genomes at the
//! paper's caps (lab inventory, max 5 solar), in every environment.
//!
//! `cargo bench -p pulvinus-common --bench develop`. Prints the median of
//! several repetitions, since these machines are shared and noisy.

use pulvinus_common::genome::DEFAULT_LAYOUT;
use pulvinus_common::{Caps, Environment, SeededRng, Variation, develop};
use rand::SeedableRng;
use std::hint::black_box;
use std::time::Instant;

fn main() {
    let genomes_per_rep = 20_000;
    let reps = 7;
    let caps = Caps::with_max_solar(5).expect("inventory caps");
    let mut rng = SeededRng::seed_from_u64(2017);
    let variation = Variation::default();
    // Random genomes plus a few rounds of offspring, like a population mid-run.
    let mut genomes: Vec<_> = (0..genomes_per_rep)
        .map(|_| variation.random_genome(&DEFAULT_LAYOUT, &mut rng))
        .collect();
    for i in 0..genomes.len() {
        let other = genomes[(i * 7919) % genomes.len()].clone();
        genomes[i] = variation.offspring(&genomes[i], &other, &mut rng);
    }
    println!("development of {genomes_per_rep} random genomes, median of {reps} repetitions");
    for env in Environment::ALL {
        let mut rates = Vec::new();
        let mut modules = 0usize;
        for _ in 0..reps {
            modules = 0;
            let start = Instant::now();
            for g in &genomes {
                let plan = develop(black_box(g), env, &caps).expect("valid genome");
                modules += plan.modules.len();
                black_box(&plan);
            }
            rates.push(genomes.len() as f64 / start.elapsed().as_secs_f64());
        }
        rates.sort_by(f64::total_cmp);
        println!(
            "  {:<12} {:>10.0} body plans/s  (min {:.0}, max {:.0}; {:.1} modules per plan)",
            env.name(),
            rates[reps / 2],
            rates[0],
            rates[reps - 1],
            modules as f64 / genomes.len() as f64
        );
    }
}
