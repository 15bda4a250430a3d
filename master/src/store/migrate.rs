//! Migrating a run store to the current schema version. The caller holds
//! the run's lock.
//!
//! - Version 1: every value kept, the genomes and traces moved from each
//!   evaluation's row into one packed batch per round
//!   ([`super::packed`]), the checkpoint packed. The new store is built
//!   beside the old one (`run.db.migrating`), checked, synced, and renamed
//!   over it, so a crash at any moment leaves either the old store or the
//!   new one, whole.
//! - Version 2: its tables are version 3's and its zlib streams still
//!   read, so only its number changes (one SQLite transaction); what is
//!   committed after is zstd.

use super::{APPLICATION_ID, DATABASE, RunStore, SCHEMA, SCHEMA_VERSION, packed};
use anyhow::{Context, Result, ensure};
use rusqlite::{Connection, OptionalExtension, params};
use std::path::Path;

/// The scalar columns both versions share, copied as they are.
const SHARED: &str = "id, round, origin, parent, second_parent, rival, accepted, status, reason, fitness, light, energy, angular_movement, modules, servos, panels, phenotype, cache_hit, worker, seconds";

pub(super) fn v2_to_v3(conn: &Connection) -> Result<()> {
    let version: i32 = conn.query_row("PRAGMA user_version", [], |r| r.get(0))?;
    ensure!(
        version == 2,
        "the store is at schema version {version}, not 2"
    );
    conn.execute_batch("PRAGMA user_version = 3;")
        .context("renumbering the store to schema version 3")?;
    Ok(())
}

pub(super) fn v1_to_current(dir: &Path) -> Result<()> {
    let path = dir.join(DATABASE);
    let fresh = dir.join(format!("{DATABASE}.migrating"));
    let _ = std::fs::remove_file(&fresh);
    // The old store's write-ahead log folded in and removed, so no log of
    // the old file is left to be applied to the new one.
    let old_conn = Connection::open(&path)?;
    let mode: String = old_conn
        .query_row("PRAGMA journal_mode = DELETE", [], |r| r.get(0))
        .with_context(|| {
            format!(
                "closing the write-ahead log of {} (is another program reading it?)",
                path.display()
            )
        })?;
    ensure!(
        mode.eq_ignore_ascii_case("delete"),
        "{} stays in {mode} mode (is another program reading it?)",
        path.display()
    );
    drop(old_conn);
    let old = RunStore::open(dir)?;
    ensure!(
        old.version == 1,
        "{} is not at schema version 1",
        path.display()
    );

    let mut new =
        Connection::open(&fresh).with_context(|| format!("creating {}", fresh.display()))?;
    new.execute_batch(&format!(
        "PRAGMA application_id = {APPLICATION_ID};
         PRAGMA user_version = {SCHEMA_VERSION};
         {SCHEMA}"
    ))?;
    // (Attached outside the transaction: SQLite refuses it inside one.)
    new.execute("ATTACH DATABASE ?1 AS old", params![path.to_string_lossy()])?;
    let tx = new.transaction()?;
    tx.execute_batch(&format!(
        "INSERT INTO meta SELECT key, value FROM old.meta;
         INSERT INTO rounds SELECT round, evaluations, best_fitness, mean_fitness, population FROM old.rounds;
         INSERT INTO evaluations ({SHARED}, trace_steps)
             SELECT {SHARED}, length(movement_trace) / 8 FROM old.evaluations ORDER BY id;"
    ))?;
    let checkpoint: Option<(i64, String)> = tx
        .query_row(
            "SELECT round, state FROM old.checkpoint WHERE id = 1",
            [],
            |r| Ok((r.get(0)?, r.get(1)?)),
        )
        .optional()?;
    if let Some((round, state)) = checkpoint {
        tx.execute(
            "INSERT INTO checkpoint (id, round, state) VALUES (1, ?1, ?2)",
            params![round, packed::pack_text(&state)],
        )?;
    }
    // One batch per round, as version 2 commits them.
    let rounds: Vec<(i64, i64, i64)> = {
        let mut stmt = tx.prepare(
            "SELECT MIN(id), MAX(id), COUNT(*) FROM old.evaluations GROUP BY round ORDER BY MIN(id)",
        )?;
        let rows = stmt.query_map([], |r| Ok((r.get(0)?, r.get(1)?, r.get(2)?)))?;
        rows.collect::<rusqlite::Result<_>>()?
    };
    let mut batches = rounds.iter().peekable();
    let mut genomes: Vec<String> = vec![];
    let mut traces: Vec<Vec<f64>> = vec![];
    {
        let mut insert = tx.prepare(
            "INSERT INTO evaluation_data (first, count, genomes, traces) VALUES (?1, ?2, ?3, ?4)",
        )?;
        old.for_each_evaluation(true, |row, genome, trace| {
            let &&(first, last, count) = batches
                .peek()
                .context("an evaluation outside every round")?;
            ensure!(
                last - first + 1 == count && row.id as i64 == first + genomes.len() as i64,
                "round of evaluations {first}..{last} is not numbered one after another"
            );
            genomes.push(genome);
            traces.push(trace);
            if genomes.len() as i64 == count {
                insert.execute(params![
                    first,
                    count,
                    packed::pack_genomes(genomes.iter().map(String::as_str)),
                    packed::pack_traces(traces.iter().map(Vec::as_slice)),
                ])?;
                genomes.clear();
                traces.clear();
                batches.next();
            }
            Ok(())
        })?;
    }
    ensure!(batches.next().is_none(), "a round without its evaluations");
    tx.commit()?;
    new.execute("DETACH DATABASE old", [])?;
    let count = |conn: &Connection, table: &str| -> Result<i64> {
        Ok(conn.query_row(&format!("SELECT COUNT(*) FROM {table}"), [], |r| r.get(0))?)
    };
    let old_conn = &old.conn;
    for table in ["meta", "evaluations", "rounds", "checkpoint"] {
        ensure!(
            count(&new, table)? == count(old_conn, table)?,
            "the migrated {table} table lost rows"
        );
    }
    new.execute_batch("PRAGMA journal_mode = WAL;")?;
    drop(new);
    drop(old);
    std::fs::File::open(&fresh)?.sync_all()?;
    std::fs::rename(&fresh, &path)
        .with_context(|| format!("replacing {} with its migration", path.display()))?;
    if let Ok(d) = std::fs::File::open(dir) {
        let _ = d.sync_all();
    }
    Ok(())
}
