//! The run store: one SQLite database (`run.db`) per run directory.
//!
//! It holds the run's configuration, every evaluation (genome, fitness
//! parts, angular-movement trace, status, cache hit, timing), each round's
//! population, and the checkpoint (GA state with its RNG) to resume from.
//! A round is committed in one transaction, so a crash at any moment leaves
//! the store at the end of a whole round. `evaluations.csv` beside it is an
//! export for pandas and R, appended after each commit and rewritten from
//! the database on resume.
//!
//! While a master runs in a directory it holds [`RunLock`] on
//! `master.lock` there, so a second master is refused instead of racing
//! the first to commit the same rounds.
//!
//! A database that is not a pulvinus run (another application's, a newer
//! schema, a truncated or corrupt file) is refused with an error that says
//! so; nothing stored is ever overwritten: creating a run where one exists
//! is refused, and a resumed run only appends.

pub mod csv;
pub mod files;

use crate::evolve::ga::{GaState, Origin};
use anyhow::{Context, Result, bail};
use pulvinus_common::scenario::{Evaluation, Status};
use rusqlite::{Connection, OptionalExtension, params};
use serde::{Deserialize, Serialize};
use std::io::Write;
use std::path::{Path, PathBuf};

/// `PRAGMA application_id` of a pulvinus run database ("PLVN").
const APPLICATION_ID: i32 = 0x504c_564e;
/// Schema version (`PRAGMA user_version`).
const SCHEMA_VERSION: i32 = 1;

pub const DATABASE: &str = "run.db";
/// The lock file a running master holds (its content: PID and host).
pub const LOCK_FILE: &str = "master.lock";

/// A master's exclusive hold on a run directory: an advisory lock
/// (`flock`) on `DIR/master.lock`. The kernel releases it when the process
/// dies, however it dies, so a stale lock file never blocks `resume`.
#[derive(Debug)]
pub struct RunLock {
    _file: std::fs::File,
}

/// This machine's name, for lock messages.
fn host_name() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .ok()
        .or_else(|| std::env::var("HOSTNAME").ok())
        .map(|h| h.trim().to_owned())
        .filter(|h| !h.is_empty())
        .unwrap_or_else(|| "an unknown host".into())
}

impl RunLock {
    /// Takes the lock on `dir` (creating the directory), or says who holds it.
    pub fn acquire(dir: &Path) -> Result<RunLock> {
        use std::io::Read;
        std::fs::create_dir_all(dir)
            .with_context(|| format!("creating run directory {}", dir.display()))?;
        let path = dir.join(LOCK_FILE);
        let mut file = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&path)
            .with_context(|| format!("opening {}", path.display()))?;
        match file.try_lock() {
            Ok(()) => {
                file.set_len(0)?;
                writeln!(file, "{} {}", std::process::id(), host_name())?;
                file.sync_data()?;
                Ok(RunLock { _file: file })
            }
            Err(std::fs::TryLockError::WouldBlock) => {
                let mut holder = String::new();
                let _ = file.read_to_string(&mut holder);
                let mut words = holder.split_whitespace();
                let (pid, host) = (words.next(), words.next());
                match (pid, host) {
                    (Some(pid), Some(host)) => bail!(
                        "{} is in use by PID {pid} on {host}: another master is running this run; wait for it or stop it first",
                        dir.display()
                    ),
                    _ => bail!(
                        "{} is in use by another master (it is starting); wait for it or stop it first",
                        dir.display()
                    ),
                }
            }
            Err(std::fs::TryLockError::Error(e)) => {
                Err(e).with_context(|| format!("locking {}", path.display()))
            }
        }
    }
}
pub use csv::EVALUATIONS_CSV;

/// One evaluation as stored.
#[derive(Clone, Debug, PartialEq)]
pub struct EvaluationRow {
    pub id: u64,
    pub round: u64,
    pub origin: Origin,
    pub accepted: bool,
    pub evaluation: Evaluation,
    pub modules: u32,
    pub servos: u32,
    pub panels: u32,
    pub genome_json: String,
    /// Canonical hash of the phenotype and scenario (the cache key).
    pub phenotype: [u8; 32],
    pub cache_hit: bool,
    pub worker: String,
    pub seconds: f64,
}

/// A summary of one committed round.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RoundSummary {
    pub round: u64,
    pub evaluations: u64,
    pub best_fitness: f64,
    pub mean_fitness: f64,
}

/// What a file that is not a run store (or a damaged one) is called.
fn not_ours(path: &Path) -> String {
    format!(
        "{} is not a pulvinus run database (or it is damaged)",
        path.display()
    )
}

pub struct RunStore {
    conn: Connection,
    dir: PathBuf,
}

/// An origin as the store's columns: its kind, and (parent, second
/// parent, rival), an initial genome's index standing as its parent.
pub(crate) fn origin_columns(origin: &Origin) -> (&'static str, [Option<u64>; 3]) {
    match *origin {
        Origin::Initial { index } => ("initial", [Some(index as u64), None, None]),
        Origin::Offspring {
            parent,
            second,
            rival,
        } => (
            "offspring",
            [Some(parent as u64), Some(second as u64), Some(rival as u64)],
        ),
    }
}

fn trace_bytes(trace: &[f64]) -> Vec<u8> {
    trace.iter().flat_map(|x| x.to_le_bytes()).collect()
}

fn trace_from_bytes(bytes: &[u8]) -> Vec<f64> {
    bytes
        .chunks_exact(8)
        .map(|c| f64::from_le_bytes(c.try_into().expect("8 bytes")))
        .collect()
}

fn status_from(name: &str, reason: Option<String>) -> Status {
    let reason = reason.unwrap_or_default();
    match name {
        "ok" => Status::Ok,
        "broken" => Status::Broken(reason),
        "unstable" => Status::Unstable(reason),
        _ => Status::Failed(reason),
    }
}

impl RunStore {
    fn path(dir: &Path) -> PathBuf {
        dir.join(DATABASE)
    }

    /// Refuses a directory that already holds a run (before anything
    /// starts, and again on creation).
    pub fn refuse_existing(dir: &Path) -> Result<()> {
        if Self::path(dir).exists() {
            bail!(
                "{} already holds a run; continue it with `master resume {}` or choose another --out",
                dir.display(),
                dir.display()
            );
        }
        Ok(())
    }

    /// Creates a new run store in `dir` with its configuration (JSON).
    /// Refuses if the directory already holds a run.
    pub fn create(dir: &Path, config_json: &str) -> Result<Self> {
        std::fs::create_dir_all(dir)
            .with_context(|| format!("creating run directory {}", dir.display()))?;
        Self::refuse_existing(dir)?;
        let path = Self::path(dir);
        // Built under a temporary name and renamed into place once complete,
        // so a crash during creation never leaves a half-made run.db behind.
        let fresh = dir.join(format!("{DATABASE}.creating"));
        let _ = std::fs::remove_file(&fresh);
        let conn =
            Connection::open(&fresh).with_context(|| format!("creating {}", fresh.display()))?;
        conn.execute_batch(&format!(
            "PRAGMA application_id = {APPLICATION_ID};
             PRAGMA user_version = {SCHEMA_VERSION};
             PRAGMA synchronous = FULL;
             CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
             CREATE TABLE evaluations (
                id INTEGER PRIMARY KEY,
                round INTEGER NOT NULL,
                origin TEXT NOT NULL,
                parent INTEGER, second_parent INTEGER, rival INTEGER,
                accepted INTEGER NOT NULL,
                status TEXT NOT NULL,
                reason TEXT,
                fitness REAL NOT NULL,
                light REAL NOT NULL,
                energy REAL NOT NULL,
                angular_movement REAL NOT NULL,
                movement_trace BLOB NOT NULL,
                modules INTEGER NOT NULL, servos INTEGER NOT NULL, panels INTEGER NOT NULL,
                genome TEXT NOT NULL,
                phenotype BLOB NOT NULL,
                cache_hit INTEGER NOT NULL,
                worker TEXT NOT NULL,
                seconds REAL NOT NULL);
             CREATE INDEX evaluations_phenotype ON evaluations (phenotype);
             CREATE TABLE rounds (
                round INTEGER PRIMARY KEY,
                evaluations INTEGER NOT NULL,
                best_fitness REAL NOT NULL,
                mean_fitness REAL NOT NULL,
                population TEXT NOT NULL);
             CREATE TABLE checkpoint (id INTEGER PRIMARY KEY CHECK (id = 1), round INTEGER NOT NULL, state TEXT NOT NULL);"
        ))
        .with_context(|| format!("initialising {}", path.display()))?;
        conn.execute(
            "INSERT INTO meta (key, value) VALUES ('config', ?1)",
            params![config_json],
        )?;
        drop(conn);
        std::fs::write(dir.join(EVALUATIONS_CSV), csv::HEADER)
            .with_context(|| format!("writing {}", dir.join(EVALUATIONS_CSV).display()))?;
        std::fs::File::open(&fresh)?.sync_all()?;
        std::fs::rename(&fresh, &path).with_context(|| format!("creating {}", path.display()))?;
        let conn =
            Connection::open(&path).with_context(|| format!("opening {}", path.display()))?;
        conn.execute_batch("PRAGMA journal_mode = WAL; PRAGMA synchronous = FULL;")?;
        Ok(RunStore {
            conn,
            dir: dir.to_owned(),
        })
    }

    /// Opens an existing run store, checking that it is one.
    pub fn open(dir: &Path) -> Result<Self> {
        let path = Self::path(dir);
        if !path.exists() {
            bail!("{} holds no run (no {DATABASE})", dir.display());
        }
        let conn =
            Connection::open(&path).with_context(|| format!("opening {}", path.display()))?;
        Self::check_identity(&conn, &path)?;
        let not_ours = || not_ours(&path);
        let check: String = conn
            .query_row("PRAGMA quick_check", [], |r| r.get(0))
            .with_context(not_ours)?;
        if check != "ok" {
            bail!(
                "{}: integrity check failed: {}; restore {DATABASE} from a backup (evaluations.csv beside it lists every committed evaluation)",
                not_ours(),
                pulvinus_common::one_line(&check, 120)
            );
        }
        conn.execute_batch("PRAGMA synchronous = FULL;")?;
        Ok(RunStore {
            conn,
            dir: dir.to_owned(),
        })
    }

    /// Opens a run store only to read it, while its master may be writing
    /// it (a dashboard polls it): read-only, checking that it is a pulvinus
    /// store of this schema but not its integrity (a whole-file check on
    /// every poll would cost more than the reads).
    pub fn open_read_only(dir: &Path) -> Result<Self> {
        let path = Self::path(dir);
        if !path.exists() {
            bail!("{} holds no run (no {DATABASE})", dir.display());
        }
        let conn = Connection::open_with_flags(
            &path,
            rusqlite::OpenFlags::SQLITE_OPEN_READ_ONLY | rusqlite::OpenFlags::SQLITE_OPEN_NO_MUTEX,
        )
        .with_context(|| format!("opening {} to read", path.display()))?;
        // A master holds the write lock for a moment each round.
        conn.busy_timeout(std::time::Duration::from_secs(2))?;
        Self::check_identity(&conn, &path)?;
        Ok(RunStore {
            conn,
            dir: dir.to_owned(),
        })
    }

    /// Refuses a database that is not a pulvinus run store of this schema.
    fn check_identity(conn: &Connection, path: &Path) -> Result<()> {
        let not_ours = || not_ours(path);
        let app: i32 = conn
            .query_row("PRAGMA application_id", [], |r| r.get(0))
            .with_context(not_ours)?;
        if app != APPLICATION_ID {
            bail!("{}: application_id {app:#x} is not pulvinus's", not_ours());
        }
        let version: i32 = conn
            .query_row("PRAGMA user_version", [], |r| r.get(0))
            .with_context(not_ours)?;
        if version != SCHEMA_VERSION {
            bail!(
                "{} has schema version {version}; this master reads version {SCHEMA_VERSION}",
                path.display()
            );
        }
        Ok(())
    }

    pub fn config_json(&self) -> Result<String> {
        self.conn
            .query_row("SELECT value FROM meta WHERE key = 'config'", [], |r| {
                r.get(0)
            })
            .context("the run database has no configuration")
    }

    /// Replaces the run's stored configuration (`master resume
    /// --evaluations N` raises its budget).
    pub fn set_config_json(&mut self, config_json: &str) -> Result<()> {
        self.conn
            .execute(
                "UPDATE meta SET value = ?1 WHERE key = 'config'",
                params![config_json],
            )
            .context("storing the run's new configuration")?;
        Ok(())
    }

    /// The checkpoint of the last committed round, if any round was committed.
    pub fn checkpoint(&self) -> Result<Option<GaState>> {
        let text: Option<String> = self
            .conn
            .query_row("SELECT state FROM checkpoint WHERE id = 1", [], |r| {
                r.get(0)
            })
            .optional()?;
        text.map(|t| {
            serde_json::from_str(&t).context("the checkpoint in the run database does not parse")
        })
        .transpose()
    }

    /// Commits one round: its evaluations, its population and the checkpoint,
    /// in one transaction; then appends the rows to `evaluations.csv`.
    pub fn commit_round(
        &mut self,
        rows: &[EvaluationRow],
        summary: &RoundSummary,
        state: &GaState,
    ) -> Result<()> {
        let population: Vec<(u64, f64)> = state
            .population
            .iter()
            .map(|m| (m.evaluation, m.fitness))
            .collect();
        let tx = self.conn.transaction()?;
        {
            let mut insert = tx.prepare_cached(
                "INSERT INTO evaluations (id, round, origin, parent, second_parent, rival, accepted, status, reason,
                    fitness, light, energy, angular_movement, movement_trace, modules, servos, panels, genome,
                    phenotype, cache_hit, worker, seconds)
                 VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11, ?12, ?13, ?14, ?15, ?16, ?17, ?18, ?19, ?20, ?21, ?22)",
            )?;
            for r in rows {
                let (origin, [parent, second, rival]) = origin_columns(&r.origin);
                let e = &r.evaluation;
                insert.execute(params![
                    r.id as i64,
                    r.round as i64,
                    origin,
                    parent.map(|v| v as i64),
                    second.map(|v| v as i64),
                    rival.map(|v| v as i64),
                    r.accepted,
                    e.status.name(),
                    e.status.reason(),
                    e.fitness,
                    e.light,
                    e.energy,
                    e.angular_movement,
                    trace_bytes(&e.movement_trace),
                    r.modules,
                    r.servos,
                    r.panels,
                    r.genome_json,
                    &r.phenotype[..],
                    r.cache_hit,
                    r.worker,
                    r.seconds,
                ])?;
            }
            // A round the budget cut short, finished under a larger budget,
            // is committed again whole.
            tx.execute(
                "INSERT INTO rounds (round, evaluations, best_fitness, mean_fitness, population) VALUES (?1, ?2, ?3, ?4, ?5)
                 ON CONFLICT (round) DO UPDATE SET evaluations = excluded.evaluations,
                    best_fitness = excluded.best_fitness, mean_fitness = excluded.mean_fitness,
                    population = excluded.population",
                params![
                    summary.round as i64,
                    summary.evaluations as i64,
                    summary.best_fitness,
                    summary.mean_fitness,
                    serde_json::to_string(&population)?
                ],
            )?;
            tx.execute(
                "INSERT INTO checkpoint (id, round, state) VALUES (1, ?1, ?2)
                 ON CONFLICT (id) DO UPDATE SET round = excluded.round, state = excluded.state",
                params![summary.round as i64, serde_json::to_string(state)?],
            )?;
        }
        tx.commit()
            .context("committing the round to the run database")?;
        let mut csv = std::fs::OpenOptions::new()
            .append(true)
            .open(self.dir.join(EVALUATIONS_CSV))?;
        let mut text = String::new();
        for r in rows {
            csv::Line::of(r).push_to(&mut text);
        }
        csv.write_all(text.as_bytes())?;
        Ok(())
    }

    /// Every stored evaluation by phenotype hash, first occurrence first:
    /// what the phenotype cache knew when the last round was committed.
    pub fn cached_evaluations(&self) -> Result<Vec<([u8; 32], Evaluation)>> {
        let mut stmt = self.conn.prepare(
            "SELECT phenotype, status, reason, fitness, light, energy, angular_movement, movement_trace
             FROM evaluations WHERE cache_hit = 0 ORDER BY id",
        )?;
        let rows = stmt.query_map([], |r| {
            let key: Vec<u8> = r.get(0)?;
            let status: String = r.get(1)?;
            let reason: Option<String> = r.get(2)?;
            let trace: Vec<u8> = r.get(7)?;
            Ok((
                key,
                Evaluation {
                    status: status_from(&status, reason),
                    fitness: r.get(3)?,
                    light: r.get(4)?,
                    energy: r.get(5)?,
                    angular_movement: r.get(6)?,
                    movement_trace: trace_from_bytes(&trace),
                },
            ))
        })?;
        let mut out = Vec::new();
        for row in rows {
            let (key, e) = row?;
            let key: [u8; 32] = key
                .as_slice()
                .try_into()
                .context("a stored phenotype hash is not 32 bytes")?;
            out.push((key, e));
        }
        Ok(out)
    }

    /// The best stored evaluation (highest fitness, earliest on ties).
    pub fn best(&self) -> Result<Option<(u64, f64)>> {
        Ok(self
            .conn
            .query_row(
                "SELECT id, fitness FROM evaluations ORDER BY fitness DESC, id ASC LIMIT 1",
                [],
                |r| Ok((r.get::<_, i64>(0)? as u64, r.get::<_, f64>(1)?)),
            )
            .optional()?)
    }

    /// Every stored evaluation's number and fitness, in evaluation order
    /// (the fitness curves of a report).
    pub fn fitnesses(&self) -> Result<Vec<(u64, f64)>> {
        let mut stmt = self
            .conn
            .prepare("SELECT id, fitness FROM evaluations ORDER BY id")?;
        let rows = stmt.query_map([], |r| {
            Ok((r.get::<_, i64>(0)? as u64, r.get::<_, f64>(1)?))
        })?;
        Ok(rows.collect::<rusqlite::Result<_>>()?)
    }

    /// The committed rounds that end after `evaluations` evaluations, in
    /// order (a fitness curve, read as it grows).
    pub fn rounds_after(&self, evaluations: u64) -> Result<Vec<RoundSummary>> {
        let mut stmt = self.conn.prepare(
            "SELECT round, evaluations, best_fitness, mean_fitness FROM rounds WHERE evaluations > ?1 ORDER BY round",
        )?;
        let rows = stmt.query_map(params![evaluations as i64], |r| {
            Ok(RoundSummary {
                round: r.get::<_, i64>(0)? as u64,
                evaluations: r.get::<_, i64>(1)? as u64,
                best_fitness: r.get(2)?,
                mean_fitness: r.get(3)?,
            })
        })?;
        Ok(rows.collect::<rusqlite::Result<_>>()?)
    }

    /// Per worker name, the evaluations it made (cache hits and failures
    /// under the names the store gives them), the most first.
    pub fn evaluations_by_worker(&self) -> Result<Vec<(String, u64)>> {
        let mut stmt = self.conn.prepare(
            "SELECT worker, COUNT(*) AS n FROM evaluations GROUP BY worker ORDER BY n DESC, worker",
        )?;
        let rows = stmt.query_map([], |r| Ok((r.get(0)?, r.get::<_, i64>(1)? as u64)))?;
        Ok(rows.collect::<rusqlite::Result<_>>()?)
    }

    /// Counts of evaluations and cache hits stored.
    pub fn counts(&self) -> Result<(u64, u64)> {
        Ok(self.conn.query_row(
            "SELECT COUNT(*), COALESCE(SUM(cache_hit), 0) FROM evaluations",
            [],
            |r| Ok((r.get::<_, i64>(0)? as u64, r.get::<_, i64>(1)? as u64)),
        )?)
    }

    /// The seconds the stored evaluations took on their workers, summed
    /// (how busy the evaluation slots were).
    pub fn evaluation_seconds(&self) -> Result<f64> {
        Ok(self
            .conn
            .query_row("SELECT total(seconds) FROM evaluations", [], |r| r.get(0))?)
    }

    /// Rewrites `evaluations.csv` from the database (after a resume, so the
    /// export matches exactly what was committed).
    pub fn export_csv(&self) -> Result<()> {
        let mut stmt = self.conn.prepare(
            "SELECT id, round, origin, parent, second_parent, rival, accepted, status, reason, fitness, light, energy,
                    angular_movement, modules, servos, panels, cache_hit, worker, seconds
             FROM evaluations ORDER BY id",
        )?;
        let mut text = String::from(csv::HEADER);
        let mut rows = stmt.query([])?;
        while let Some(r) = rows.next()? {
            let (origin, status, worker): (String, String, String) =
                (r.get(2)?, r.get(7)?, r.get(17)?);
            let reason: Option<String> = r.get(8)?;
            let id = |i: usize| -> rusqlite::Result<Option<u64>> {
                Ok(r.get::<_, Option<i64>>(i)?.map(|v| v as u64))
            };
            csv::Line {
                id: r.get::<_, i64>(0)? as u64,
                round: r.get::<_, i64>(1)? as u64,
                origin: &origin,
                parents: [id(3)?, id(4)?, id(5)?],
                accepted: r.get(6)?,
                status: &status,
                fitness: r.get(9)?,
                light: r.get(10)?,
                energy: r.get(11)?,
                angular_movement: r.get(12)?,
                modules: r.get(13)?,
                servos: r.get(14)?,
                panels: r.get(15)?,
                cache_hit: r.get(16)?,
                worker: &worker,
                seconds: r.get(18)?,
                reason: reason.as_deref().unwrap_or(""),
            }
            .push_to(&mut text);
        }
        pulvinus_common::write_atomically(&self.dir.join(EVALUATIONS_CSV), text.as_bytes())?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use pulvinus_common::SeededRng;
    use rand::SeedableRng;

    fn row(id: u64) -> EvaluationRow {
        EvaluationRow {
            id,
            round: 0,
            origin: Origin::Initial { index: id as usize },
            accepted: true,
            evaluation: Evaluation {
                status: Status::Unstable("spun, fast".into()),
                fitness: 0.1 + 0.2,
                light: 1.0 / 3.0,
                energy: 2.0,
                angular_movement: 0.5,
                movement_trace: vec![0.0, 0.25],
            },
            modules: 3,
            servos: 1,
            panels: 1,
            genome_json: "{}".into(),
            phenotype: [id as u8; 32],
            cache_hit: false,
            worker: "local".into(),
            seconds: 0.01,
        }
    }

    fn state() -> GaState {
        GaState {
            rng: SeededRng::seed_from_u64(1),
            population: vec![],
            evaluations: 2,
            rounds: 1,
            cut: None,
        }
    }

    #[test]
    fn a_round_round_trips_bit_for_bit() {
        let dir = tempfile::tempdir().unwrap();
        let mut store = RunStore::create(dir.path(), "{\"x\":1}").unwrap();
        let mut offspring = row(1);
        offspring.origin = Origin::Offspring {
            parent: 0,
            second: 1,
            rival: 0,
        };
        let rows = vec![row(0), offspring];
        let summary = RoundSummary {
            round: 0,
            evaluations: 2,
            best_fitness: 0.3,
            mean_fitness: 0.3,
        };
        store.commit_round(&rows, &summary, &state()).unwrap();
        drop(store);
        let store = RunStore::open(dir.path()).unwrap();
        assert_eq!(store.config_json().unwrap(), "{\"x\":1}");
        assert_eq!(store.checkpoint().unwrap().unwrap(), state());
        let cached = store.cached_evaluations().unwrap();
        assert_eq!(cached.len(), 2);
        assert_eq!(cached[0].1.fitness.to_bits(), (0.1f64 + 0.2).to_bits());
        assert_eq!(cached[1].1, rows[1].evaluation);
        let csv = std::fs::read_to_string(dir.path().join(EVALUATIONS_CSV)).unwrap();
        store.export_csv().unwrap();
        assert_eq!(
            std::fs::read_to_string(dir.path().join(EVALUATIONS_CSV)).unwrap(),
            csv
        );
        assert!(csv.contains("\"spun, fast\""));
        assert!(csv.contains("\n1,0,offspring,0,1,0,1,unstable,"), "{csv}");
        assert!(csv.contains("\n0,0,initial,0,,,1,unstable,"), "{csv}");
    }

    #[test]
    fn an_existing_run_is_never_overwritten() {
        let dir = tempfile::tempdir().unwrap();
        RunStore::create(dir.path(), "{}").unwrap();
        let e = RunStore::create(dir.path(), "{}")
            .err()
            .unwrap()
            .to_string();
        assert!(
            e.contains("already holds a run") && e.contains("resume"),
            "{e}"
        );
    }

    #[test]
    fn foreign_and_corrupt_databases_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        // Another application's SQLite database.
        let foreign = Connection::open(dir.path().join(DATABASE)).unwrap();
        foreign
            .execute_batch("CREATE TABLE t (x); INSERT INTO t VALUES (1);")
            .unwrap();
        drop(foreign);
        let e = RunStore::open(dir.path()).err().unwrap().to_string();
        assert!(e.contains("not a pulvinus run database"), "{e}");
        // Not a database at all.
        std::fs::write(
            dir.path().join(DATABASE),
            b"this is not sqlite, just some text that is long enough",
        )
        .unwrap();
        let e = format!("{:#}", RunStore::open(dir.path()).err().unwrap());
        assert!(e.contains("not a pulvinus run database"), "{e}");
    }

    /// A store with one committed round of 500 rows, all in run.db.
    fn stored_round() -> tempfile::TempDir {
        let dir = tempfile::tempdir().unwrap();
        let mut store = RunStore::create(dir.path(), "{}").unwrap();
        let rows: Vec<EvaluationRow> = (0..500).map(row).collect();
        let summary = RoundSummary {
            round: 0,
            evaluations: 500,
            best_fitness: 0.3,
            mean_fitness: 0.3,
        };
        store.commit_round(&rows, &summary, &state()).unwrap();
        store
            .conn
            .execute_batch("PRAGMA wal_checkpoint(TRUNCATE);")
            .unwrap();
        drop(store);
        dir
    }

    /// Found by review: a damaged page printed the whole 101-line report.
    #[test]
    fn a_damaged_database_is_refused_in_one_line() {
        let dir = stored_round();
        let path = dir.path().join(DATABASE);
        let mut bytes = std::fs::read(&path).unwrap();
        // Scribble over pages 2 to 5 (the tables' roots and first leaves).
        for b in &mut bytes[4096..5 * 4096] {
            *b = 0xa5;
        }
        std::fs::write(&path, &bytes).unwrap();
        let e = format!("{:#}", RunStore::open(dir.path()).err().unwrap());
        assert!(
            e.contains("integrity") || e.contains("not a pulvinus run"),
            "{e}"
        );
        assert!(!e.contains('\n') && e.len() < 600, "{} bytes: {e}", e.len());
    }

    #[test]
    fn a_second_master_is_refused_and_a_dead_one_does_not_block() {
        let dir = tempfile::tempdir().unwrap();
        let first = RunLock::acquire(dir.path()).unwrap();
        let e = RunLock::acquire(dir.path()).unwrap_err().to_string();
        let pid = std::process::id().to_string();
        assert!(e.contains(&format!("in use by PID {pid} on ")), "{e}");
        drop(first);
        // The lock file stays behind, as after a kill -9; it blocks nothing.
        assert!(dir.path().join(LOCK_FILE).exists());
        RunLock::acquire(dir.path()).unwrap();
    }

    #[test]
    fn a_truncated_database_is_refused_without_damage() {
        let dir = stored_round();
        let path = dir.path().join(DATABASE);
        let bytes = std::fs::read(&path).unwrap();
        std::fs::write(&path, &bytes[..bytes.len() / 2]).unwrap();
        let e = format!("{:#}", RunStore::open(dir.path()).err().unwrap());
        assert!(
            e.contains("not a pulvinus run database") || e.contains("integrity"),
            "{e}"
        );
        // The file is left as it was found.
        assert_eq!(std::fs::read(&path).unwrap().len(), bytes.len() / 2);
    }
}
