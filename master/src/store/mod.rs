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
mod migrate;
pub mod packed;
pub mod writer;

use crate::evolve::ga::{CutRound, GaState, Member, Origin};
use anyhow::{Context, Result, bail};
use pulvinus_common::scenario::{Evaluation, Status};
use rusqlite::{Connection, OptionalExtension, params};
use serde::{Deserialize, Serialize};
use std::io::Write;
use std::path::{Path, PathBuf};

/// `PRAGMA application_id` of a pulvinus run database ("PLVN").
const APPLICATION_ID: i32 = 0x504c_564e;
/// Schema version (`PRAGMA user_version`). Version 1 (until 2026-12-18)
/// kept each evaluation's genome JSON and trace in its row; version 2
/// packs them per committed batch (`evaluation_data`, see [`packed`]) as
/// zlib streams; version 3 (since 2026-12-22) writes zstd frames there,
/// each stream telling by its first bytes which it is. Older stores are
/// read as they are and migrated when a run is continued: version 1
/// rebuilt, version 2 only renumbered (its zlib streams stay and read).
const SCHEMA_VERSION: i32 = 3;
const OLDEST_SCHEMA: i32 = 1;

/// The tables of a new store (version [`SCHEMA_VERSION`]).
const SCHEMA: &str = "CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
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
        trace_steps INTEGER NOT NULL,
        modules INTEGER NOT NULL, servos INTEGER NOT NULL, panels INTEGER NOT NULL,
        phenotype BLOB NOT NULL,
        cache_hit INTEGER NOT NULL,
        worker TEXT NOT NULL,
        seconds REAL NOT NULL);
     CREATE TABLE evaluation_data (
        first INTEGER PRIMARY KEY,
        count INTEGER NOT NULL,
        genomes BLOB NOT NULL,
        traces BLOB NOT NULL);
     CREATE TABLE rounds (
        round INTEGER PRIMARY KEY,
        evaluations INTEGER NOT NULL,
        best_fitness REAL NOT NULL,
        mean_fitness REAL NOT NULL,
        population TEXT NOT NULL);
     CREATE TABLE checkpoint (id INTEGER PRIMARY KEY CHECK (id = 1), round INTEGER NOT NULL, state BLOB NOT NULL);";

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

/// This build's physics fingerprint in hex: what a run store records of
/// the simulator that made its evaluations.
pub fn physics_fingerprint_hex() -> String {
    use pulvinus_worker::fingerprint::{hex, physics_fingerprint};
    hex(&physics_fingerprint())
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

/// The checkpoint as stored: the GA's state with each population
/// member's genome left out when it is in `evaluation_data` (schema 2
/// writes them so: the genomes are stored once, not again every round);
/// a checkpoint migrated from schema 1 carries them.
#[derive(Serialize, Deserialize)]
pub(crate) struct StoredState {
    rng: pulvinus_common::SeededRng,
    population: Vec<StoredMember>,
    evaluations: u64,
    rounds: u64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    cut: Option<StoredCut>,
    /// MAP-Elites' cell of each member (the archive); absent for the GA.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    cells: Vec<u32>,
}

#[derive(Serialize, Deserialize)]
struct StoredMember {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    genome: Option<pulvinus_common::Genome>,
    fitness: f64,
    evaluation: u64,
}

#[derive(Serialize, Deserialize)]
struct StoredCut {
    drawn: usize,
    parents: Vec<StoredMember>,
}

impl StoredState {
    /// `state` without its genomes (what a round's commit needs of it: the
    /// master hands this, not the whole state, to the store's thread).
    pub(crate) fn slim(state: &GaState) -> StoredState {
        let members = |ms: &[Member]| {
            ms.iter()
                .map(|m| StoredMember {
                    genome: None,
                    fitness: m.fitness,
                    evaluation: m.evaluation,
                })
                .collect()
        };
        StoredState {
            rng: state.rng.clone(),
            population: members(&state.population),
            evaluations: state.evaluations,
            rounds: state.rounds,
            cut: state.cut.as_ref().map(|c| StoredCut {
                drawn: c.drawn,
                parents: members(&c.parents),
            }),
            cells: state.cells.clone(),
        }
    }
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
    /// Its schema version: [`SCHEMA_VERSION`], or an older one opened to read.
    version: i32,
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
        Origin::Elites { parent, second } => (
            "offspring",
            [Some(parent as u64), Some(second as u64), None],
        ),
    }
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

/// The columns every schema version stores the same way, as read back.
const STORED_COLUMNS: &str =
    "id, phenotype, cache_hit, status, reason, fitness, light, energy, angular_movement";
const STORED_COLUMN_COUNT: usize = 9;

/// One evaluation's stored columns (but its genome and trace).
pub(crate) struct StoredColumns {
    pub id: u64,
    pub phenotype: [u8; 32],
    pub cache_hit: bool,
    status: String,
    reason: Option<String>,
    fitness: f64,
    light: f64,
    energy: f64,
    angular_movement: f64,
    /// The length of its movement trace.
    pub trace_steps: usize,
}

impl StoredColumns {
    /// From a row of `STORED_COLUMNS` followed by the trace's length.
    fn read(r: &rusqlite::Row<'_>) -> Result<StoredColumns> {
        let key: Vec<u8> = r.get(1)?;
        Ok(StoredColumns {
            id: r.get::<_, i64>(0)? as u64,
            phenotype: key
                .as_slice()
                .try_into()
                .context("a stored phenotype hash is not 32 bytes")?,
            cache_hit: r.get(2)?,
            status: r.get(3)?,
            reason: r.get(4)?,
            fitness: r.get(5)?,
            light: r.get(6)?,
            energy: r.get(7)?,
            angular_movement: r.get(8)?,
            trace_steps: r.get::<_, i64>(STORED_COLUMN_COUNT)? as usize,
        })
    }

    /// The evaluation, with its trace.
    pub fn evaluation(&self, movement_trace: Vec<f64>) -> Evaluation {
        Evaluation {
            status: status_from(&self.status, self.reason.clone()),
            fitness: self.fitness,
            light: self.light,
            energy: self.energy,
            angular_movement: self.angular_movement,
            movement_trace,
        }
    }
}

impl RunStore {
    pub(crate) fn path(dir: &Path) -> PathBuf {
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
             {SCHEMA}"
        ))
        .with_context(|| format!("initialising {}", path.display()))?;
        conn.execute(
            "INSERT INTO meta (key, value) VALUES ('config', ?1)",
            params![config_json],
        )?;
        conn.execute(
            "INSERT INTO meta (key, value) VALUES ('physics_fingerprint', ?1)",
            params![physics_fingerprint_hex()],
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
            version: SCHEMA_VERSION,
        })
    }

    /// Opens an existing run store to continue the run: a store of an
    /// older schema is first migrated to this one (docs/data.md), in a new
    /// file renamed over the old one once complete, so a crash at any
    /// moment leaves one whole store. Call it holding the run's lock.
    pub fn open_to_continue(dir: &Path) -> Result<Self> {
        let store = Self::open(dir)?;
        if store.version == SCHEMA_VERSION {
            return Ok(store);
        }
        let from = store.version;
        tracing::info!(
            dir = %dir.display(),
            "migrating {DATABASE} from schema version {from} to {SCHEMA_VERSION}"
        );
        if from == 1 {
            drop(store);
            migrate::v1_to_current(dir)?;
        } else {
            migrate::v2_to_v3(&store.conn)?;
            drop(store);
        }
        let store = Self::open(dir)?;
        anyhow::ensure!(
            store.version == SCHEMA_VERSION,
            "{} is still at schema version {} after its migration",
            Self::path(dir).display(),
            store.version
        );
        Ok(store)
    }

    /// Opens an existing run store, checking that it is one.
    pub fn open(dir: &Path) -> Result<Self> {
        let path = Self::path(dir);
        if !path.exists() {
            bail!("{} holds no run (no {DATABASE})", dir.display());
        }
        let conn =
            Connection::open(&path).with_context(|| format!("opening {}", path.display()))?;
        let version = Self::check_identity(&conn, &path)?;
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
            version,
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
        let version = Self::check_identity(&conn, &path)?;
        Ok(RunStore {
            conn,
            dir: dir.to_owned(),
            version,
        })
    }

    /// Refuses a database that is not a pulvinus run store of a schema this
    /// master reads; gives its schema version.
    fn check_identity(conn: &Connection, path: &Path) -> Result<i32> {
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
        if !(OLDEST_SCHEMA..=SCHEMA_VERSION).contains(&version) {
            bail!(
                "{} has schema version {version}; this master reads versions {OLDEST_SCHEMA} to {SCHEMA_VERSION}",
                path.display()
            );
        }
        Ok(version)
    }

    pub fn config_json(&self) -> Result<String> {
        self.conn
            .query_row("SELECT value FROM meta WHERE key = 'config'", [], |r| {
                r.get(0)
            })
            .context("the run database has no configuration")
    }

    /// The physics fingerprint of the build that created the run
    /// (`pulvinus_worker::fingerprint`, in hex), or None for a run
    /// created before runs recorded it.
    pub fn physics_fingerprint(&self) -> Result<Option<String>> {
        self.conn
            .query_row(
                "SELECT value FROM meta WHERE key = 'physics_fingerprint'",
                [],
                |r| r.get(0),
            )
            .optional()
            .context("reading the run's physics fingerprint")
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
        // Packed JSON since schema 2, JSON text before.
        let stored: Option<rusqlite::types::Value> = self
            .conn
            .query_row("SELECT state FROM checkpoint WHERE id = 1", [], |r| {
                r.get(0)
            })
            .optional()?;
        let text = match stored {
            None => return Ok(None),
            Some(rusqlite::types::Value::Text(t)) => t,
            Some(rusqlite::types::Value::Blob(b)) => packed::unpack_text(&b, "checkpoint")?,
            Some(_) => bail!("the checkpoint in the run database is neither text nor packed"),
        };
        let stored: StoredState = serde_json::from_str(&text)
            .context("the checkpoint in the run database does not parse")?;
        let members = |ms: Vec<StoredMember>| -> Result<Vec<Member>> {
            ms.into_iter()
                .map(|m| {
                    let genome = match m.genome {
                        Some(g) => g,
                        None => {
                            let (json, _) =
                                self.genome_and_trace(m.evaluation)?.with_context(|| {
                                    format!(
                                        "the checkpoint's member, evaluation {}, is not stored",
                                        m.evaluation
                                    )
                                })?;
                            serde_json::from_str(&json).with_context(|| {
                                format!(
                                    "the stored genome of evaluation {} does not parse",
                                    m.evaluation
                                )
                            })?
                        }
                    };
                    Ok(Member {
                        genome,
                        fitness: m.fitness,
                        evaluation: m.evaluation,
                    })
                })
                .collect()
        };
        Ok(Some(GaState {
            rng: stored.rng,
            population: members(stored.population)?,
            evaluations: stored.evaluations,
            rounds: stored.rounds,
            cut: stored
                .cut
                .map(|c| -> Result<CutRound> {
                    Ok(CutRound {
                        drawn: c.drawn,
                        parents: members(c.parents)?,
                    })
                })
                .transpose()?,
            cells: stored.cells,
        }))
    }

    /// Commits one round: its evaluations, its population and the checkpoint,
    /// in one transaction; then appends the rows to `evaluations.csv`.
    pub fn commit_round(
        &mut self,
        rows: &[EvaluationRow],
        summary: &RoundSummary,
        state: &GaState,
    ) -> Result<()> {
        self.commit_slim_round(rows, summary, &StoredState::slim(state))
    }

    /// [`commit_round`](Self::commit_round) with the GA's state already
    /// slimmed to what is stored.
    pub(crate) fn commit_slim_round(
        &mut self,
        rows: &[EvaluationRow],
        summary: &RoundSummary,
        state: &StoredState,
    ) -> Result<()> {
        anyhow::ensure!(
            self.version == SCHEMA_VERSION,
            "a store of schema version {} is only read; open it with open_to_continue to migrate it",
            self.version
        );
        anyhow::ensure!(
            rows.windows(2).all(|w| w[1].id == w[0].id + 1),
            "a committed batch's evaluations are numbered one after another"
        );
        let population: Vec<(u64, f64)> = state
            .population
            .iter()
            .map(|m| (m.evaluation, m.fitness))
            .collect();
        let genomes = packed::pack_genomes(rows.iter().map(|r| r.genome_json.as_str()));
        let traces =
            packed::pack_traces(rows.iter().map(|r| r.evaluation.movement_trace.as_slice()));
        let checkpoint = packed::pack_text(&serde_json::to_string(state)?);
        let tx = self.conn.transaction()?;
        {
            let mut insert = tx.prepare_cached(
                "INSERT INTO evaluations (id, round, origin, parent, second_parent, rival, accepted, status, reason,
                    fitness, light, energy, angular_movement, trace_steps, modules, servos, panels,
                    phenotype, cache_hit, worker, seconds)
                 VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11, ?12, ?13, ?14, ?15, ?16, ?17, ?18, ?19, ?20, ?21)",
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
                    e.movement_trace.len() as i64,
                    r.modules,
                    r.servos,
                    r.panels,
                    &r.phenotype[..],
                    r.cache_hit,
                    r.worker,
                    r.seconds,
                ])?;
            }
            if let Some(first) = rows.first() {
                tx.execute(
                    "INSERT INTO evaluation_data (first, count, genomes, traces) VALUES (?1, ?2, ?3, ?4)",
                    params![first.id as i64, rows.len() as i64, genomes, traces],
                )?;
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
                params![summary.round as i64, checkpoint],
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
        let mut out = Vec::new();
        self.for_each_evaluation(false, |row, _genome, trace| {
            if !row.cache_hit {
                out.push((row.phenotype, row.evaluation(trace)));
            }
            Ok(())
        })?;
        Ok(out)
    }

    /// The genome (JSON) and movement trace of evaluation `id`, or None if
    /// it is not stored.
    pub fn genome_and_trace(&self, id: u64) -> Result<Option<(String, Vec<f64>)>> {
        if self.version == 1 {
            let row: Option<(String, Vec<u8>)> = self
                .conn
                .query_row(
                    "SELECT genome, movement_trace FROM evaluations WHERE id = ?1",
                    params![id as i64],
                    |r| Ok((r.get(0)?, r.get(1)?)),
                )
                .optional()?;
            return Ok(row.map(|(g, t)| (g, trace_from_bytes(&t))));
        }
        let batch: Option<(i64, i64, Vec<u8>, Vec<u8>)> = self
            .conn
            .query_row(
                "SELECT first, count, genomes, traces FROM evaluation_data WHERE first <= ?1 ORDER BY first DESC LIMIT 1",
                params![id as i64],
                |r| Ok((r.get(0)?, r.get(1)?, r.get(2)?, r.get(3)?)),
            )
            .optional()?;
        let Some((first, count, genomes, traces)) = batch else {
            return Ok(None);
        };
        let index = id as i64 - first;
        if index >= count {
            return Ok(None);
        }
        let rows = self.batch_rows(first, count)?;
        let steps: Vec<usize> = rows.iter().map(|r| r.trace_steps).collect();
        let mut genomes = packed::unpack_genomes(&genomes, count as usize)?;
        let mut traces = packed::unpack_traces(&traces, &steps)?;
        let i = index as usize;
        Ok(Some((
            std::mem::take(&mut genomes[i]),
            std::mem::take(&mut traces[i]),
        )))
    }

    /// Calls `f` with every stored evaluation in order: its columns, its
    /// genome's JSON (only if `genomes`, else empty) and its trace.
    pub(crate) fn for_each_evaluation(
        &self,
        genomes: bool,
        mut f: impl FnMut(&StoredColumns, String, Vec<f64>) -> Result<()>,
    ) -> Result<()> {
        if self.version == 1 {
            let mut stmt = self.conn.prepare(&format!(
                "SELECT {STORED_COLUMNS}, length(movement_trace) / 8, movement_trace, {} FROM evaluations ORDER BY id",
                if genomes { "genome" } else { "''" }
            ))?;
            let mut rows = stmt.query([])?;
            while let Some(r) = rows.next()? {
                let columns = StoredColumns::read(r)?;
                let trace: Vec<u8> = r.get(STORED_COLUMN_COUNT + 1)?;
                let genome: String = r.get(STORED_COLUMN_COUNT + 2)?;
                f(&columns, genome, trace_from_bytes(&trace))?;
            }
            return Ok(());
        }
        let mut batches = self.conn.prepare(&format!(
            "SELECT first, count, {}, traces FROM evaluation_data ORDER BY first",
            if genomes { "genomes" } else { "NULL" }
        ))?;
        let mut rows = batches.query([])?;
        while let Some(r) = rows.next()? {
            let (first, count): (i64, i64) = (r.get(0)?, r.get(1)?);
            let packed_genomes: Option<Vec<u8>> = r.get(2)?;
            let packed_traces: Vec<u8> = r.get(3)?;
            let columns = self.batch_rows(first, count)?;
            let steps: Vec<usize> = columns.iter().map(|c| c.trace_steps).collect();
            let traces = packed::unpack_traces(&packed_traces, &steps)?;
            let genomes = match packed_genomes {
                Some(g) => packed::unpack_genomes(&g, count as usize)?,
                None => vec![String::new(); count as usize],
            };
            for ((c, g), t) in columns.iter().zip(genomes).zip(traces) {
                f(c, g, t)?;
            }
        }
        Ok(())
    }

    /// The rows of the batch of `count` evaluations from `first`, checked
    /// to be all there.
    fn batch_rows(&self, first: i64, count: i64) -> Result<Vec<StoredColumns>> {
        let mut stmt = self.conn.prepare_cached(&format!(
            "SELECT {STORED_COLUMNS}, trace_steps FROM evaluations WHERE id >= ?1 AND id < ?1 + ?2 ORDER BY id"
        ))?;
        let mut rows = stmt.query(params![first, count])?;
        let mut out = Vec::with_capacity(count as usize);
        while let Some(r) = rows.next()? {
            out.push(StoredColumns::read(r)?);
        }
        anyhow::ensure!(
            out.len() as i64 == count,
            "the stored batch of evaluations from {first} has {} rows where it should have {count} (the run database is damaged)",
            out.len()
        );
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

    /// Every evaluation that ended `ok`, in evaluation order: its fitness
    /// and what MAP-Elites' descriptors read of it (a report's archives).
    pub fn behaviours(&self) -> Result<Vec<(f64, crate::evolve::archive::Traits)>> {
        let mut stmt = self.conn.prepare(
            "SELECT fitness, panels, servos, modules, angular_movement FROM evaluations WHERE status = 'ok' ORDER BY id",
        )?;
        let rows = stmt.query_map([], |r| {
            Ok((
                r.get::<_, f64>(0)?,
                crate::evolve::archive::Traits {
                    panels: r.get::<_, i64>(1)?.max(0) as usize,
                    servos: r.get::<_, i64>(2)?.max(0) as usize,
                    modules: r.get::<_, i64>(3)?.max(0) as usize,
                    movement: r.get(4)?,
                },
            ))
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
            cells: vec![],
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
        for r in &rows {
            let (genome, trace) = store.genome_and_trace(r.id).unwrap().unwrap();
            assert_eq!(
                (genome, trace),
                (r.genome_json.clone(), r.evaluation.movement_trace.clone())
            );
        }
        assert_eq!(store.genome_and_trace(2).unwrap(), None);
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

    /// Schema version 1, as masters before 2026-12-18 created it.
    const V1_SCHEMA: &str = "CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
         CREATE TABLE evaluations (id INTEGER PRIMARY KEY, round INTEGER NOT NULL, origin TEXT NOT NULL,
            parent INTEGER, second_parent INTEGER, rival INTEGER, accepted INTEGER NOT NULL,
            status TEXT NOT NULL, reason TEXT, fitness REAL NOT NULL, light REAL NOT NULL,
            energy REAL NOT NULL, angular_movement REAL NOT NULL, movement_trace BLOB NOT NULL,
            modules INTEGER NOT NULL, servos INTEGER NOT NULL, panels INTEGER NOT NULL,
            genome TEXT NOT NULL, phenotype BLOB NOT NULL, cache_hit INTEGER NOT NULL,
            worker TEXT NOT NULL, seconds REAL NOT NULL);
         CREATE INDEX evaluations_phenotype ON evaluations (phenotype);
         CREATE TABLE rounds (round INTEGER PRIMARY KEY, evaluations INTEGER NOT NULL,
            best_fitness REAL NOT NULL, mean_fitness REAL NOT NULL, population TEXT NOT NULL);
         CREATE TABLE checkpoint (id INTEGER PRIMARY KEY CHECK (id = 1), round INTEGER NOT NULL, state TEXT NOT NULL);";

    /// A version-1 store of `rounds` rounds of `per_round` rows, its last
    /// round left in the write-ahead log, as a killed master leaves it.
    fn version_1_store(dir: &Path, rounds: u64, per_round: u64) -> Vec<EvaluationRow> {
        let building = tempfile::tempdir().unwrap();
        let mut conn = Connection::open(building.path().join(DATABASE)).unwrap();
        conn.execute_batch(&format!(
            "PRAGMA application_id = {APPLICATION_ID}; PRAGMA user_version = 1; {V1_SCHEMA}
             INSERT INTO meta VALUES ('config', '{{\"x\":1}}');
             PRAGMA journal_mode = WAL; PRAGMA wal_autocheckpoint = 0;"
        ))
        .unwrap();
        let mut all = vec![];
        for round in 0..rounds {
            let tx = conn.transaction().unwrap();
            for i in 0..per_round {
                let id = round * per_round + i;
                let mut r = row(id);
                r.round = round;
                r.cache_hit = id % 3 == 2;
                r.genome_json = format!("{{\"states\":[{id}],\"note\":\"a, \\\"quoted\\\" one\"}}");
                r.evaluation.movement_trace = (0..100).map(|s| (s * id) as f64 * 1e-3).collect();
                r.evaluation.status = if id.is_multiple_of(4) {
                    Status::Ok
                } else {
                    Status::Broken(format!("joint {id}"))
                };
                let (origin, [p, s2, rv]) = origin_columns(&r.origin);
                let trace = packed::trace_bytes([r.evaluation.movement_trace.as_slice()]);
                tx.execute(
                    "INSERT INTO evaluations VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11, ?12, ?13, ?14, ?15, ?16, ?17, ?18, ?19, ?20, ?21, ?22)",
                    params![id as i64, round as i64, origin, p.map(|v| v as i64), s2.map(|v| v as i64), rv.map(|v| v as i64),
                        r.accepted, r.evaluation.status.name(), r.evaluation.status.reason(), r.evaluation.fitness,
                        r.evaluation.light, r.evaluation.energy, r.evaluation.angular_movement, trace, r.modules,
                        r.servos, r.panels, r.genome_json, &r.phenotype[..], r.cache_hit, r.worker, r.seconds],
                )
                .unwrap();
                all.push(r);
            }
            let population = format!("[[{},0.3]]", round * per_round);
            tx.execute(
                "INSERT INTO rounds VALUES (?1, ?2, 0.3, 0.3, ?3)",
                params![round as i64, ((round + 1) * per_round) as i64, population],
            )
            .unwrap();
            tx.execute(
                "INSERT INTO checkpoint VALUES (1, ?1, ?2) ON CONFLICT (id) DO UPDATE SET round = excluded.round, state = excluded.state",
                params![round as i64, serde_json::to_string(&state()).unwrap()],
            )
            .unwrap();
            tx.commit().unwrap();
        }
        // Copied while open in WAL mode without a checkpoint, as a kill -9
        // leaves it: the rounds live only in run.db-wal.
        for file in [DATABASE, "run.db-wal"] {
            std::fs::copy(building.path().join(file), dir.join(file)).unwrap();
        }
        drop(conn);
        all
    }

    /// A version-1 store reads as it is, then migrates to version 2 with
    /// every value kept (the rows' genomes and traces, the checkpoint, the
    /// rounds, the CSV export byte for byte), and takes new rounds.
    #[test]
    fn a_version_1_store_reads_and_migrates_without_loss() {
        let dir = tempfile::tempdir().unwrap();
        let rows = version_1_store(dir.path(), 4, 23);
        assert!(dir.path().join("run.db-wal").exists());
        let old = RunStore::open(dir.path()).unwrap();
        assert_eq!(old.version, 1);
        let cached_before = old.cached_evaluations().unwrap();
        assert_eq!(
            cached_before.len(),
            rows.iter().filter(|r| !r.cache_hit).count()
        );
        assert_eq!(old.checkpoint().unwrap().unwrap(), state());
        assert_eq!(
            old.genome_and_trace(50).unwrap().unwrap(),
            (
                rows[50].genome_json.clone(),
                rows[50].evaluation.movement_trace.clone()
            )
        );
        old.export_csv().unwrap();
        let csv_before = std::fs::read(dir.path().join(EVALUATIONS_CSV)).unwrap();
        let rounds_before = old.rounds_after(0).unwrap();
        // A commit to a store only read is refused.
        let mut old = old;
        let e = old
            .commit_round(&[row(92)], &rounds_before[0], &state())
            .unwrap_err();
        assert!(e.to_string().contains("migrate"), "{e}");
        drop(old);

        let mut store = RunStore::open_to_continue(dir.path()).unwrap();
        assert_eq!(store.version, SCHEMA_VERSION);
        assert!(!dir.path().join(format!("{DATABASE}.migrating")).exists());
        assert_eq!(store.config_json().unwrap(), "{\"x\":1}");
        assert_eq!(store.checkpoint().unwrap().unwrap(), state());
        assert_eq!(store.rounds_after(0).unwrap(), rounds_before);
        assert_eq!(store.cached_evaluations().unwrap(), cached_before);
        for r in &rows {
            let (genome, trace) = store.genome_and_trace(r.id).unwrap().unwrap();
            assert_eq!(genome, r.genome_json);
            let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&trace), bits(&r.evaluation.movement_trace));
        }
        store.export_csv().unwrap();
        assert_eq!(
            std::fs::read(dir.path().join(EVALUATIONS_CSV)).unwrap(),
            csv_before
        );
        let batches: i64 = store
            .conn
            .query_row("SELECT COUNT(*) FROM evaluation_data", [], |r| r.get(0))
            .unwrap();
        assert_eq!(batches, 4);
        // It continues: a new round commits and reads back.
        let mut next = row(92);
        next.round = 4;
        let summary = RoundSummary {
            round: 4,
            evaluations: 93,
            best_fitness: 0.3,
            mean_fitness: 0.3,
        };
        store
            .commit_round(&[next.clone()], &summary, &state())
            .unwrap();
        assert_eq!(
            store.genome_and_trace(92).unwrap().unwrap(),
            (next.genome_json, next.evaluation.movement_trace)
        );
        drop(store);
        // Opening again migrates nothing.
        assert_eq!(
            RunStore::open_to_continue(dir.path()).unwrap().version,
            SCHEMA_VERSION
        );
    }

    /// A version-2 store (zlib streams) reads as it is; continued, it is
    /// renumbered in place, its old batches still read beside the new
    /// zstd ones, and its checkpoint and rows are unchanged.
    #[test]
    fn a_version_2_store_reads_and_continues() {
        let dir = tempfile::tempdir().unwrap();
        let mut store = RunStore::create(dir.path(), "{\"x\":1}").unwrap();
        let summary = |round: u64| RoundSummary {
            round,
            evaluations: round + 1,
            best_fitness: 0.3,
            mean_fitness: 0.3,
        };
        let mut first = row(0);
        first.genome_json = "{\"states\":[0]}".into();
        store
            .commit_round(&[first.clone()], &summary(0), &state())
            .unwrap();
        // As version 2 wrote it: zlib streams, user_version 2.
        let zlib = packed::zlib;
        let trace = packed::trace_bytes([first.evaluation.movement_trace.as_slice()]);
        let checkpoint = serde_json::to_string(&StoredState::slim(&state())).unwrap();
        store
            .conn
            .execute(
                "UPDATE evaluation_data SET genomes = ?1, traces = ?2",
                params![zlib(first.genome_json.as_bytes()), zlib(&trace)],
            )
            .unwrap();
        store
            .conn
            .execute(
                "UPDATE checkpoint SET state = ?1",
                params![zlib(checkpoint.as_bytes())],
            )
            .unwrap();
        store
            .conn
            .execute_batch("PRAGMA user_version = 2;")
            .unwrap();
        drop(store);

        let mut old = RunStore::open(dir.path()).unwrap();
        assert_eq!(old.version, 2);
        assert_eq!(old.checkpoint().unwrap().unwrap(), state());
        let back = (
            first.genome_json.clone(),
            first.evaluation.movement_trace.clone(),
        );
        assert_eq!(old.genome_and_trace(0).unwrap().unwrap(), back);
        let e = old
            .commit_round(&[row(1)], &summary(1), &state())
            .unwrap_err();
        assert!(e.to_string().contains("migrate"), "{e}");
        drop(old);

        let mut store = RunStore::open_to_continue(dir.path()).unwrap();
        assert_eq!(store.version, SCHEMA_VERSION);
        assert_eq!(store.genome_and_trace(0).unwrap().unwrap(), back);
        let mut next = row(1);
        next.round = 1;
        store
            .commit_round(&[next.clone()], &summary(1), &state())
            .unwrap();
        assert_eq!(
            store.genome_and_trace(1).unwrap().unwrap(),
            (next.genome_json, next.evaluation.movement_trace)
        );
        assert_eq!(store.genome_and_trace(0).unwrap().unwrap(), back);
        let heads: Vec<Vec<u8>> = store
            .conn
            .prepare("SELECT substr(genomes, 1, 4) FROM evaluation_data ORDER BY first")
            .unwrap()
            .query_map([], |r| r.get(0))
            .unwrap()
            .collect::<rusqlite::Result<_>>()
            .unwrap();
        assert_eq!(heads[0][0], 0x78, "the old batch stays zlib");
        assert_eq!(heads[1], packed::ZSTD_MAGIC, "the new one is zstd");
        drop(store);
        assert_eq!(RunStore::open(dir.path()).unwrap().version, SCHEMA_VERSION);
    }

    /// A newer schema than this master knows is refused by name.
    #[test]
    fn a_newer_schema_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        drop(RunStore::create(dir.path(), "{}").unwrap());
        let conn = Connection::open(dir.path().join(DATABASE)).unwrap();
        conn.execute_batch("PRAGMA user_version = 9;").unwrap();
        drop(conn);
        let e = format!("{:#}", RunStore::open(dir.path()).err().unwrap());
        assert!(
            e.contains("schema version 9") && e.contains("versions 1 to 3"),
            "{e}"
        );
    }
}
