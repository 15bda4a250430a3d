//! What packing a run's batches costs the store's thread, and what it
//! saves on disk: every committed batch of a real run's `run.db`, its
//! genomes' JSON lines and its traces' floats, packed again the way the
//! store packs them now (`pulvinus_master::store::packed`, zstd) and the
//! way schema version 2 did (zlib-rs at level 4 for genomes and 1 for
//! traces), each timed over all the run's batches, the median of
//! `--passes` passes: bytes per evaluation and ms per batch.
//!
//! `cargo bench -p pulvinus-master --bench packing -- [--run DIR] [--passes N]`
//! (default: a 4 600-evaluation run made for the bench; a default
//! 46 000-evaluation run, `master run --out DIR`, gives the figures of
//! docs/data.md).

use flate2::Compression;
use flate2::write::ZlibEncoder;
use pulvinus_master::store::packed;
use rusqlite::Connection;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

mod support;
use support::arg;

/// One batch: its genomes' JSON lines and its traces' little-endian bytes.
struct Batch {
    genomes: Vec<String>,
    traces: Vec<f64>,
}

fn load(run: &Path) -> (Vec<Batch>, usize) {
    let conn = Connection::open_with_flags(
        run.join("run.db"),
        rusqlite::OpenFlags::SQLITE_OPEN_READ_ONLY,
    )
    .expect("opening run.db");
    let mut steps = conn
        .prepare("SELECT trace_steps FROM evaluations ORDER BY id")
        .unwrap();
    let steps: Vec<usize> = steps
        .query_map([], |r| r.get::<_, i64>(0))
        .unwrap()
        .map(|s| s.unwrap() as usize)
        .collect();
    let mut stmt = conn
        .prepare("SELECT first, count, genomes, traces FROM evaluation_data ORDER BY first")
        .unwrap();
    let batches: Vec<Batch> = stmt
        .query_map([], |r| {
            Ok((
                r.get::<_, i64>(0)? as usize,
                r.get::<_, i64>(1)? as usize,
                r.get::<_, Vec<u8>>(2)?,
                r.get::<_, Vec<u8>>(3)?,
            ))
        })
        .unwrap()
        .map(|row| {
            let (first, count, genomes, traces) = row.unwrap();
            let steps = &steps[first..first + count];
            Batch {
                genomes: packed::unpack_genomes(&genomes, count).expect("genomes unpack"),
                traces: packed::unpack_traces(&traces, steps)
                    .expect("traces unpack")
                    .concat(),
            }
        })
        .collect();
    (batches, steps.len())
}

fn zlib(bytes: &[u8], level: u32) -> Vec<u8> {
    let mut encoder = ZlibEncoder::new(Vec::new(), Compression::new(level));
    encoder.write_all(bytes).unwrap();
    encoder.finish().unwrap()
}

/// Bytes per evaluation and the median ms per batch of `pack` over
/// `batches`.
fn measure(
    batches: &[Batch],
    evaluations: usize,
    passes: u64,
    pack: impl Fn(&Batch) -> Vec<u8>,
) -> (f64, f64) {
    let mut bytes = 0;
    let mut times = vec![];
    for _ in 0..passes.max(1) {
        let start = Instant::now();
        bytes = batches
            .iter()
            .map(|b| std::hint::black_box(pack(b)).len())
            .sum();
        times.push(start.elapsed().as_secs_f64());
    }
    times.sort_by(f64::total_cmp);
    (
        bytes as f64 / evaluations as f64,
        times[times.len() / 2] / batches.len() as f64 * 1e3,
    )
}

fn main() {
    if std::env::args().any(|a| a == "--test" || a == "--list") {
        return; // `cargo test --benches` runs this with --test: nothing to check
    }
    let raw: Vec<String> = std::env::args().collect();
    let given = raw
        .iter()
        .position(|a| a == "--run")
        .and_then(|i| raw.get(i + 1))
        .map(PathBuf::from);
    let made = tempfile::tempdir().unwrap();
    let run = given.unwrap_or_else(|| {
        let out = made.path().join("run");
        let status = std::process::Command::new(env!("CARGO_BIN_EXE_master"))
            .args(["run", "--evaluations", "4600", "--out"])
            .arg(&out)
            .env("RUST_LOG", "warn")
            .status()
            .expect("starting master");
        assert!(status.success(), "the bench's run failed");
        out
    });
    if !run.join("run.db").is_file() {
        eprintln!(
            "--run {}: no run.db there (a run directory, `master run --out DIR`)",
            run.display()
        );
        std::process::exit(2);
    }
    let (batches, evaluations) = load(&run);
    let passes = arg("--passes", 5);
    let lines = |b: &Batch| b.genomes.join("\n");
    let floats = |b: &Batch| packed::trace_bytes([b.traces.as_slice()]);
    println!(
        "{} batches, {evaluations} evaluations of {}",
        batches.len(),
        run.display()
    );
    let report = |what: &str, (bytes, ms): (f64, f64)| {
        println!("  {what}: {bytes:.0} bytes an evaluation, {ms:.3} ms a batch");
    };
    report(
        "genomes, zstd (now)",
        measure(&batches, evaluations, passes, |b| {
            packed::pack_genomes(b.genomes.iter().map(String::as_str))
        }),
    );
    report(
        "genomes, zlib level 4 (schema 2)",
        measure(&batches, evaluations, passes, |b| {
            zlib(lines(b).as_bytes(), 4)
        }),
    );
    report(
        "traces, zstd (now)",
        measure(&batches, evaluations, passes, |b| {
            packed::pack_traces([b.traces.as_slice()])
        }),
    );
    report(
        "traces, zlib level 1 (schema 2)",
        measure(&batches, evaluations, passes, |b| zlib(&floats(b), 1)),
    );
}
