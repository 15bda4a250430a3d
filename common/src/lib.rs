//! # pulvinus-common
//!
//! The pure model of pulvinus, shared by the master, the workers and the
//! tools: synchronous, with no networking, threads or physics engine.
//!
//! - [`catalogue`]: the five module types, their geometry, faces and the
//!   lab inventory caps.
//! - [`genome`]: the context-sensitive L-system genome and its JSON format;
//!   [`proto`]: its protobuf wire form.
//! - [`develop`]: genome → [`body::BodyPlan`], the plain-data robot every
//!   downstream part (simulator, hardware worker, renderer, URDF, build
//!   sheet) reads.
//! - [`controller`]: the tiny sinusoid/step network that drives each servo.
//! - [`variation`]: random genomes, mutation and crossover, RNG passed in.
//! - [`environment`]: the four environments (light path, obstacles);
//!   [`scenario`]: what an evaluation is asked and answers, and its trace.
//! - [`geometry`]: poses and exact box tests; [`light`]: light and
//!   fitness from joint angles alone (for motion measured on hardware).
//! - [`text`]: counts with their nouns for the commands' messages.

pub mod body;
mod bounded;
pub mod catalogue;
pub mod controller;
pub mod develop;
pub mod environment;
pub mod genome;
pub mod geometry;
pub mod light;
pub mod proto;
pub mod scenario;
pub mod text;
pub mod variation;

pub use body::BodyPlan;
pub use catalogue::{Caps, ModuleKind};
pub use develop::develop;
pub use environment::Environment;
pub use genome::{Genome, GenomeError};
pub use variation::Variation;

pub use bounded::{MAX_RULES, MAX_STATES};

/// The RNG every seeded part of pulvinus uses: ChaCha8, portable and
/// serialisable (a run's checkpoint stores its state).
pub type SeededRng = rand_chacha::ChaCha8Rng;

/// Writes `bytes` to `path` through a temporary file and a rename, so a
/// crash leaves the old content or the new, never a torn file.
pub fn write_atomically(path: &std::path::Path, bytes: &[u8]) -> std::io::Result<()> {
    use std::io::Write;
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(std::path::Path::new("."));
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tmp = dir.join(format!(".{name}.tmp{}", std::process::id()));
    {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
    }
    std::fs::rename(&tmp, path)
}

/// A file that could not be written, named.
#[derive(Debug, thiserror::Error)]
#[error("writing {}: {source}", path.display())]
pub struct WriteError {
    pub path: std::path::PathBuf,
    #[source]
    pub source: std::io::Error,
}

/// Writes an output file atomically ([`write_atomically`]), making its
/// directory first if needed; the error names the file. The one way the
/// commands write what they produce.
pub fn write_file(path: &std::path::Path, bytes: &[u8]) -> Result<(), WriteError> {
    let named = |source| WriteError {
        path: path.to_owned(),
        source,
    };
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(named)?;
    }
    write_atomically(path, bytes).map_err(named)
}

/// Reads a UTF-8 text file of at most `limit` bytes. The size is counted
/// as the file is read, not taken from its metadata, so a device or a FIFO
/// (`/dev/zero`, whose size reads as 0) is refused at the limit instead of
/// filling memory. The error (`FileTooLarge`, or `InvalidData` for text
/// that is not UTF-8) says what is wrong; callers add the path.
pub fn read_text_bounded(path: &std::path::Path, limit: u64) -> std::io::Result<String> {
    use std::io::Read;
    let file = std::fs::File::open(path)?;
    let mut bytes = Vec::new();
    file.take(limit.saturating_add(1)).read_to_end(&mut bytes)?;
    if bytes.len() as u64 > limit {
        return Err(std::io::Error::new(
            std::io::ErrorKind::FileTooLarge,
            format!("larger than the {limit}-byte limit"),
        ));
    }
    String::from_utf8(bytes).map_err(|e| {
        std::io::Error::new(
            std::io::ErrorKind::InvalidData,
            format!("not UTF-8 text (byte {})", e.utf8_error().valid_up_to()),
        )
    })
}

/// `text` in one line of at most `max` characters: the first line, cut
/// short, with a count of what was left out. For messages that embed what
/// they quote (an integrity report of 100 lines, a parser echoing a 20 KB
/// line), so an error stays readable.
pub fn one_line(text: &str, max: usize) -> String {
    let mut lines = text.lines().filter(|l| !l.trim().is_empty());
    let first = lines.next().unwrap_or("").trim();
    let more = lines.count();
    let mut out: String = first.chars().take(max).collect();
    if first.chars().count() > max {
        out.push('…');
    }
    if more > 0 {
        out.push_str(&format!(" (and {more} more lines)"));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_device_is_read_only_up_to_the_limit() {
        let e = read_text_bounded(std::path::Path::new("/dev/zero"), 1000).unwrap_err();
        assert_eq!(e.kind(), std::io::ErrorKind::FileTooLarge);
        let dir = tempfile::tempdir().unwrap();
        let small = dir.path().join("small.txt");
        std::fs::write(&small, "hello").unwrap();
        assert_eq!(read_text_bounded(&small, 5).unwrap(), "hello");
        assert!(read_text_bounded(&small, 4).is_err());
        std::fs::write(&small, [0xff, 0xfe]).unwrap();
        assert_eq!(
            read_text_bounded(&small, 5).unwrap_err().kind(),
            std::io::ErrorKind::InvalidData
        );
    }

    #[test]
    fn long_messages_shrink_to_one_line() {
        let dump = "*** in database main ***\nPage 1: btree damaged\n".repeat(50);
        assert_eq!(
            one_line(&dump, 100),
            "*** in database main *** (and 99 more lines)"
        );
        assert_eq!(one_line(&"x".repeat(500), 10), "xxxxxxxxxx…");
    }
}
