//! Genome decoding must never panic, whatever the bytes: as protobuf and,
//! when they are UTF-8, as JSON. Whatever decodes must be valid, develop
//! without panicking, and round-trip through both forms.
//!
//! Run: `cargo fuzz run genome_decode` (from the repository root).
#![no_main]

use libfuzzer_sys::fuzz_target;
use pulvinus_common::{Caps, Environment, Genome, develop};

fn check(genome: Genome) {
    genome.validate().expect("decoded genomes are valid");
    let _ = develop(&genome, Environment::Constrained, &Caps::inventory()).expect("valid genomes develop");
    assert_eq!(Genome::from_protobuf(&genome.to_protobuf()).expect("protobuf round trip"), genome);
    assert_eq!(Genome::from_json(&genome.to_json()).expect("JSON round trip"), genome);
}

fuzz_target!(|data: &[u8]| {
    if let Ok(genome) = Genome::from_protobuf(data) {
        check(genome);
    }
    if let Ok(text) = std::str::from_utf8(data)
        && let Ok(genome) = Genome::from_json(text)
    {
        check(genome);
    }
});
