//! The run store's bulky columns, packed: each committed batch of
//! evaluations keeps its genomes and movement traces as two zlib streams
//! (`evaluation_data`), since relatives in one round share most of their
//! genomes and traces are mostly zeros where panels rest. At the paper's
//! length this takes a run from about 4.2 KB to under 1 KB per evaluation
//! (docs/data.md gives the layout and how to read it from Python).
//!
//! - genomes: the batch's genomes as JSON, one line each, in evaluation
//!   order (compact JSON holds no raw line break);
//! - traces: the batch's movement traces as little-endian f64, in
//!   evaluation order, each `trace_steps` values long.

use anyhow::{Context, Result, ensure};
use flate2::Compression;
use flate2::read::ZlibDecoder;
use flate2::write::ZlibEncoder;
use std::io::{Read, Write};

/// The most a batch's genomes may unpack to per genome (the bound on a
/// genome file).
const MAX_GENOME_BYTES: u64 = 1 << 20;

/// zlib's default level, for the checkpoint's text: level 9 saves ~2 %
/// more for ~2× the time.
const LEVEL: u32 = 6;

/// The traces' level: movement traces are little-endian floats that
/// deflate finds few matches in, so level 1 keeps them within 10 % of
/// level 6's size (413 against 377 bytes an evaluation over a default
/// run's 46 000) in a third of the time (0.31 against 0.85 ms a round).
const TRACE_LEVEL: u32 = 1;

/// The genomes' level: relatives in a round share most of their JSON, and
/// level 4 packs it to 249 bytes an evaluation in 1.08 ms a round, where
/// level 3 took 296 bytes and 0.97 ms, and level 6 211 bytes and 1.6 ms
/// (zlib-rs over a default run's genomes). With the traces at level 1 a
/// round is packed smaller and in 0.4 ms less than at levels 3 and 6.
const GENOME_LEVEL: u32 = 4;

fn deflate(bytes: &[u8], level: u32) -> Vec<u8> {
    let mut encoder =
        ZlibEncoder::new(Vec::with_capacity(bytes.len() / 3), Compression::new(level));
    encoder.write_all(bytes).expect("writing to memory");
    encoder.finish().expect("writing to memory")
}

/// Inflates `bytes`, refusing more than `limit` bytes of output (a damaged
/// or hostile store must not exhaust memory).
fn inflate(bytes: &[u8], limit: u64, what: &str) -> Result<Vec<u8>> {
    let mut out = Vec::new();
    ZlibDecoder::new(bytes)
        .take(limit + 1)
        .read_to_end(&mut out)
        .with_context(|| {
            format!("the stored {what} do not unpack (the run database is damaged)")
        })?;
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
    deflate(text.as_bytes(), GENOME_LEVEL)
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

/// Packs a batch's movement traces.
pub fn pack_traces<'a>(traces: impl IntoIterator<Item = &'a [f64]>) -> Vec<u8> {
    let bytes: Vec<u8> = traces
        .into_iter()
        .flatten()
        .flat_map(|x| x.to_le_bytes())
        .collect();
    deflate(&bytes, TRACE_LEVEL)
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
    deflate(text.as_bytes(), LEVEL)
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
        // A stream that unpacks to far more than its rows allow.
        let bomb = deflate(&vec![0u8; 1 << 20], LEVEL);
        let e = unpack_traces(&bomb, &[10]).unwrap_err().to_string();
        assert!(e.contains("more than 80 bytes"), "{e}");
    }
}
