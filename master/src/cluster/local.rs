//! The supervisor of local worker processes: the `worker` binary beside
//! the master, started against its loopback port and restarted when it
//! dies.

use anyhow::{Context, Result};
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

/// Local worker processes, restarted when they die, killed on drop. Each
/// has a pipe from the master on its stdin and `--watch-stdin`, so a
/// master killed outright (no drop runs) still takes its workers with it.
pub struct LocalWorkers {
    stop: Arc<std::sync::atomic::AtomicBool>,
    tasks: Vec<tokio::task::JoinHandle<()>>,
}

/// The `worker` binary beside this `master`.
pub fn worker_binary() -> Result<PathBuf> {
    let exe = std::env::current_exe().context("locating the master binary")?;
    let path = exe.with_file_name(if cfg!(windows) {
        "worker.exe"
    } else {
        "worker"
    });
    anyhow::ensure!(
        path.exists(),
        "no worker binary beside the master at {}",
        path.display()
    );
    Ok(path)
}

impl LocalWorkers {
    /// Starts `count` workers against `master_url`.
    pub fn start(count: usize, master_url: &str, token: &str) -> Result<Self> {
        let binary = worker_binary()?;
        let stop = Arc::new(std::sync::atomic::AtomicBool::new(false));
        let mut tasks = Vec::new();
        for i in 0..count {
            let (binary, url, token, stop) = (
                binary.clone(),
                master_url.to_owned(),
                token.to_owned(),
                stop.clone(),
            );
            tasks.push(tokio::spawn(async move {
                let mut restarts = 0u32;
                while !stop.load(std::sync::atomic::Ordering::SeqCst) {
                    let mut command = tokio::process::Command::new(&binary);
                    command
                        .args(["--master", &url, "--slots", "1", "--name", &format!("local-{i}"), "--retry-seconds", "10", "--watch-stdin"])
                        .env("PULVINUS_TOKEN", &token)
                        .kill_on_drop(true)
                        // Held open by this task, closed by the kernel if the
                        // master dies: the worker then leaves at once.
                        .stdin(std::process::Stdio::piped());
                    // Out of the terminal's process group: a Ctrl-C is the
                    // master's to handle (it finishes the round, then lets
                    // its workers go), not a signal that takes the workers
                    // from under it.
                    #[cfg(unix)]
                    command.process_group(0);
                    let child = command.spawn();
                    let (mut child, _lifeline) = match child {
                        Ok(mut c) => {
                            let lifeline = c.stdin.take();
                            (c, lifeline)
                        }
                        Err(e) => {
                            tracing::error!("cannot start worker {i}: {e}");
                            tokio::time::sleep(Duration::from_secs(1)).await;
                            continue;
                        }
                    };
                    loop {
                        tokio::select! {
                            status = child.wait() => {
                                if !stop.load(std::sync::atomic::Ordering::SeqCst) {
                                    restarts += 1;
                                    tracing::warn!("local worker {i} exited ({status:?}); restarting (restart {restarts})");
                                    tokio::time::sleep(Duration::from_millis(200)).await;
                                }
                                break;
                            }
                            _ = tokio::time::sleep(Duration::from_millis(200)) => {
                                if stop.load(std::sync::atomic::Ordering::SeqCst) {
                                    let _ = tokio::time::timeout(Duration::from_secs(3), child.wait()).await;
                                    let _ = child.kill().await;
                                    return;
                                }
                            }
                        }
                    }
                }
            }));
        }
        Ok(LocalWorkers { stop, tasks })
    }

    /// From now on, workers that exit are not restarted.
    pub fn begin_stop(&self) {
        self.stop.store(true, std::sync::atomic::Ordering::SeqCst);
    }

    /// Stops the workers (they were told to shut down; stragglers are killed).
    pub async fn stop(self) {
        self.begin_stop();
        for t in self.tasks {
            let _ = tokio::time::timeout(Duration::from_secs(5), t).await;
        }
    }
}
