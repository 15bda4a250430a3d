//! The run store's bulky columns, packed: each committed batch of
//! evaluations keeps its genomes and movement traces as two compressed
//! streams (`evaluation_data`), since relatives in one round share most of
//! their genomes and traces are mostly zeros where panels rest. At the
//! paper's length this takes a run from about 4.2 KB to under 1 KB per
//! evaluation (docs/data.md gives the layout and how to read it from
//! Python).
//!
//! - genomes: the batch's genomes as JSON, one line each, in evaluation
//!   order (compact JSON holds no raw line break);
//! - traces: the batch's movement traces as little-endian f64, in
//!   evaluation order, each `trace_steps` values long.
//!
//! Since schema version 3 they are written as zstd frames; stores of
//! version 2 hold zlib streams, and a version-2 store continued under
//! version 3 holds both. Each stream says which it is by its first bytes
//! (zstd's magic number; a zlib stream never begins with it), so a reader
//! needs no other record of it.

use anyhow::{Context, Result, ensure};
use flate2::read::ZlibDecoder;
use std::io::Read;

/// The first four bytes of a zstd frame (RFC 8878): a zlib stream's first
/// byte is its method and window (0x78 for every zlib writer's default),
/// never 0x28.
pub const ZSTD_MAGIC: [u8; 4] = [0x28, 0xb5, 0x2f, 0xfd];

/// The most a batch's genomes may unpack to per genome (the bound on a
/// genome file).
const MAX_GENOME_BYTES: u64 = 1 << 20;

/// zstd's level for every stream. Over a default run's rounds zstd level
/// 1 packs the genomes smaller than zlib's level 4 did, in a fifth of the
/// time, and the traces as small as zlib's level 1 in a third
/// (docs/data.md gives the figures): the store thread's round was mostly
/// deflate.
const LEVEL: i32 = 1;

fn compress(bytes: &[u8]) -> Vec<u8> {
    zstd::bulk::compress(bytes, LEVEL).expect("zstd compresses into memory")
}

/// Unpacks `bytes` (a zstd frame or a zlib stream), refusing more than
/// `limit` bytes of output (a damaged or hostile store must not exhaust
/// memory).
fn inflate(bytes: &[u8], limit: u64, what: &str) -> Result<Vec<u8>> {
    let damaged = || format!("the stored {what} do not unpack (the run database is damaged)");
    let mut out = Vec::new();
    if bytes.starts_with(&ZSTD_MAGIC) {
        zstd::stream::read::Decoder::with_buffer(bytes)
            .with_context(damaged)?
            .single_frame()
            .take(limit + 1)
            .read_to_end(&mut out)
            .with_context(damaged)?;
    } else {
        ZlibDecoder::new(bytes)
            .take(limit + 1)
            .read_to_end(&mut out)
            .with_context(damaged)?;
    }
    ensure!(
        out.len() as u64 <= limit,
        "the stored {what} unpack to more than {limit} bytes (the run database is damaged)"
    );
    Ok(out)
}

/// Packs a batch's genomes (compact JSON each).
pub fn pack_genomes<'a>(genomes: impl IntoIterator<Item = &'a str>) -> Vec<u8> {
    let mut text = String::new();
    for (i, g) in genomes.into_iter().enumerate() {
        debug_assert!(!g.contains('\n'), "compact JSON has no line break");
        if i > 0 {
            text.push('\n');
        }
        text.push_str(g);
    }
    compress(text.as_bytes())
}

/// Unpacks a batch of `count` genomes.
pub fn unpack_genomes(bytes: &[u8], count: usize) -> Result<Vec<String>> {
    let text = inflate(bytes, count as u64 * MAX_GENOME_BYTES, "genomes")?;
    let text = String::from_utf8(text).context("the stored genomes are not text")?;
    let genomes: Vec<String> = if count == 0 {
        vec![]
    } else {
        text.split('\n').map(str::to_owned).collect()
    };
    ensure!(
        genomes.len() == count,
        "a stored batch holds {} genomes where its rows say {count}",
        genomes.len()
    );
    Ok(genomes)
}

/// Movement traces as the store keeps them, before packing: little-endian
/// f64, one after another.
pub fn trace_bytes<'a>(traces: impl IntoIterator<Item = &'a [f64]>) -> Vec<u8> {
    // Slice by slice: a flat_map over every float's bytes took twice as
    // long as compressing them.
    let mut bytes = Vec::new();
    for trace in traces {
        bytes.reserve(trace.len() * 8);
        for x in trace {
            bytes.extend_from_slice(&x.to_le_bytes());
        }
    }
    bytes
}

/// Packs a batch's movement traces.
pub fn pack_traces<'a>(traces: impl IntoIterator<Item = &'a [f64]>) -> Vec<u8> {
    compress(&trace_bytes(traces))
}

/// A zlib stream of `bytes`, as schema version 2 packed them: for tests
/// of stores of that version.
#[cfg(test)]
pub(super) fn zlib(bytes: &[u8]) -> Vec<u8> {
    use std::io::Write;
    let mut encoder = flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::new(4));
    encoder.write_all(bytes).expect("writing to memory");
    encoder.finish().expect("writing to memory")
}

/// Unpacks a batch's traces, `steps[i]` values for its i-th evaluation.
pub fn unpack_traces(bytes: &[u8], steps: &[usize]) -> Result<Vec<Vec<f64>>> {
    let total: usize = steps.iter().sum();
    let raw = inflate(bytes, total as u64 * 8, "movement traces")?;
    ensure!(
        raw.len() == total * 8,
        "the stored movement traces hold {} values where their rows say {total}",
        raw.len() / 8
    );
    let mut values = raw
        .chunks_exact(8)
        .map(|c| f64::from_le_bytes(c.try_into().expect("8 bytes")));
    Ok(steps
        .iter()
        .map(|&n| values.by_ref().take(n).collect())
        .collect())
}

/// Packs a checkpoint's JSON.
pub fn pack_text(text: &str) -> Vec<u8> {
    compress(text.as_bytes())
}

/// Unpacks a checkpoint's JSON (at most 1 GiB: a population of 100 000
/// genomes at their largest).
pub fn unpack_text(bytes: &[u8], what: &str) -> Result<String> {
    String::from_utf8(inflate(bytes, 1 << 30, what)?)
        .with_context(|| format!("the stored {what} is not text"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn batches_round_trip_bit_for_bit() {
        let genomes = ["{\"states\":[]}", "{\"a\":\"x\\ny\"}", "{}"];
        let packed = pack_genomes(genomes);
        assert_eq!(unpack_genomes(&packed, 3).unwrap(), genomes);
        assert!(unpack_genomes(&packed, 2).is_err());
        assert_eq!(
            unpack_genomes(&pack_genomes([]), 0).unwrap(),
            Vec::<String>::new()
        );
        let traces: Vec<Vec<f64>> = vec![
            vec![0.0, 0.1 + 0.2, f64::MIN_POSITIVE],
            vec![],
            vec![1e-300],
        ];
        let packed = pack_traces(traces.iter().map(Vec::as_slice));
        let back = unpack_traces(&packed, &[3, 0, 1]).unwrap();
        for (a, b) in traces.iter().zip(&back) {
            let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(a), bits(b));
        }
        assert!(unpack_traces(&packed, &[3, 0, 2]).is_err());
        assert!(unpack_traces(&packed, &[3, 0]).is_err());
    }

    #[test]
    fn damaged_and_oversized_data_are_refused() {
        let e = unpack_genomes(b"not zlib at all", 1)
            .unwrap_err()
            .to_string();
        assert!(e.contains("damaged"), "{e}");
        // A damaged zstd frame: its magic, then noise.
        let mut torn = pack_genomes(["{\"states\":[1,2,3]}"]);
        torn.truncate(torn.len() - 3);
        let e = unpack_genomes(&torn, 1).unwrap_err().to_string();
        assert!(e.contains("damaged"), "{e}");
        // A stream that unpacks to far more than its rows allow, in either
        // format.
        let zeros = vec![0u8; 1 << 20];
        for bomb in [compress(&zeros), zlib(&zeros)] {
            let e = unpack_traces(&bomb, &[10]).unwrap_err().to_string();
            assert!(e.contains("more than 80 bytes"), "{e}");
        }
    }

    /// What a version-2 store holds, zlib streams, reads as it did; what
    /// is written now is zstd, and says so by its first bytes.
    #[test]
    fn zlib_batches_of_version_2_still_read() {
        let genomes = ["{\"states\":[]}", "{}"];
        let old = zlib(genomes.join("\n").as_bytes());
        assert_eq!(old[0], 0x78);
        assert_eq!(unpack_genomes(&old, 2).unwrap(), genomes);
        let trace = trace_bytes([[0.5f64, -1.0].as_slice()]);
        assert_eq!(
            unpack_traces(&zlib(&trace), &[2]).unwrap(),
            [vec![0.5, -1.0]]
        );
        assert_eq!(
            unpack_text(&zlib(b"{\"a\":1}"), "checkpoint").unwrap(),
            "{\"a\":1}"
        );
        assert!(pack_genomes(genomes).starts_with(&ZSTD_MAGIC));
        assert!(pack_traces([[0.5f64].as_slice()]).starts_with(&ZSTD_MAGIC));
        assert!(pack_text("{}").starts_with(&ZSTD_MAGIC));
    }
}
