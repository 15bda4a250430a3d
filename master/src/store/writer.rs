//! The run store on its own thread: a round's commit (packing its genomes
//! and traces, the transaction, the CSV rows) and the files after it
//! (best.json, summary.json) run while the master asks and evaluates the
//! next round. The order is the one a single thread would keep (a round's
//! files after its commit, each round after the one before), so a crash
//! at any moment still leaves the store at the end of a whole round; at
//! most one round is being written while the next is evaluated, and the
//! master waits for it before handing over the next.

use super::files::{BestFile, Summary};
use super::{EvaluationRow, RoundSummary, RunStore, StoredState};
use crate::evolve::ga::Candidate;
use anyhow::{Result, anyhow};
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::mpsc;
use std::time::Instant;

/// One round to write.
pub struct Commit {
    /// The rows without their genomes' JSON, which is written here, on
    /// the store's thread, from `batch` (row i is candidate i).
    pub rows: Vec<EvaluationRow>,
    pub batch: Arc<Vec<Candidate>>,
    pub round: RoundSummary,
    /// The GA's state after the round, without its genomes
    /// ([`StoredState::slim`]): cloning the whole state took a tenth of
    /// the master's main thread.
    pub(crate) state: StoredState,
    /// The new best robot, when the round raised the best fitness.
    pub best: Option<BestFile>,
    pub summary: Summary,
}

pub struct StoreWriter {
    to_thread: Option<mpsc::SyncSender<Commit>>,
    thread: Option<std::thread::JoinHandle<Result<f64>>>,
}

impl StoreWriter {
    /// Moves `store` (of the run in `dir`) to a writing thread.
    pub fn spawn(store: RunStore, dir: PathBuf) -> Result<StoreWriter> {
        // Rendezvous: a commit is handed over only when the one before is
        // written.
        let (to_thread, from_master) = mpsc::sync_channel::<Commit>(0);
        let thread =
            std::thread::Builder::new()
                .name("store".into())
                .spawn(move || -> Result<f64> {
                    let mut store = store;
                    let mut busy = 0.0;
                    for mut c in from_master {
                        let started = Instant::now();
                        anyhow::ensure!(
                            c.rows.len() == c.batch.len(),
                            "a commit's rows and batch differ in length"
                        );
                        for (row, candidate) in c.rows.iter_mut().zip(c.batch.iter()) {
                            row.genome_json = serde_json::to_string(&candidate.genome)?;
                        }
                        store.commit_slim_round(&c.rows, &c.round, &c.state)?;
                        if let Some(best) = &c.best {
                            best.write(&dir)?;
                        }
                        c.summary.write(&dir)?;
                        busy += started.elapsed().as_secs_f64();
                    }
                    Ok(busy)
                })?;
        Ok(StoreWriter {
            to_thread: Some(to_thread),
            thread: Some(thread),
        })
    }

    /// Hands a round over, once the round before is written; an error of
    /// the writing thread comes back here (or from [`finish`](Self::finish)).
    pub fn commit(&mut self, commit: Commit) -> Result<()> {
        let sender = self.to_thread.as_ref().expect("not finished");
        if sender.send(commit).is_err() {
            // The thread ended on an error: take it.
            return Err(self
                .finish()
                .err()
                .unwrap_or_else(|| anyhow!("the store's writing thread ended")));
        }
        Ok(())
    }

    /// Waits for every round handed over to be written; gives the seconds
    /// the thread spent writing.
    pub fn finish(&mut self) -> Result<f64> {
        self.to_thread = None;
        match self.thread.take() {
            Some(t) => t
                .join()
                .map_err(|_| anyhow!("the store's writing thread panicked"))?,
            None => Ok(0.0),
        }
    }
}

impl Drop for StoreWriter {
    fn drop(&mut self) {
        let _ = self.finish();
    }
}
