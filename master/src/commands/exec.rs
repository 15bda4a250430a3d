//! Where a command's evaluations run: the flags (`--workers`, `--listen`,
//! `--threads`, TLS, the token) and the machinery they start: threads, or
//! the gRPC service with local worker processes.

use crate::cluster;
use crate::evolve::run;
use anyhow::{Context, Result};
use clap::Args;
use std::path::PathBuf;

/// Where evaluations run.
#[derive(Args, Debug, Clone)]
pub struct ExecArgs {
    /// Local worker processes to start (default: one per core). They run
    /// the `worker` binary beside this one, on the loopback address, and
    /// are restarted if they die. 0: only remote workers (needs --listen).
    #[arg(long)]
    pub workers: Option<usize>,
    /// Also serve remote workers here, e.g. 0.0.0.0:50051. Anything but a
    /// loopback address needs --token.
    #[arg(long)]
    pub listen: Option<std::net::SocketAddr>,
    /// Shared secret workers must present (default for a loopback-only
    /// master: a random one given to the local workers).
    #[arg(long, env = "PULVINUS_TOKEN", hide_env_values = true)]
    pub token: Option<String>,
    /// Serve remote workers over TLS with this certificate (PEM); needs --tls-key.
    #[arg(long, requires = "tls_key", requires = "listen")]
    pub tls_cert: Option<PathBuf>,
    /// The private key (PEM) of --tls-cert.
    #[arg(long, requires = "tls_cert")]
    pub tls_key: Option<PathBuf>,
    /// Evaluate on this many threads of the master instead of worker processes.
    #[arg(long, conflicts_with_all = ["workers", "listen"])]
    pub threads: Option<usize>,
    /// Serve a live dashboard here, e.g. 127.0.0.1:8080 (open it in a
    /// browser): the fitness curves, evaluations/s and the time left, the
    /// workers, and the best robot so far, animated. Anything but a
    /// loopback address needs --token (open it as http://HOST:PORT/?token=…).
    #[arg(long, value_name = "ADDRESS")]
    pub dashboard: Option<std::net::SocketAddr>,
}

/// A fresh random token for a master that serves only its own local workers.
fn random_token() -> String {
    use rand::TryRng;
    let mut bytes = [0u8; 16];
    rand::rngs::SysRng.try_fill_bytes(&mut bytes).ok();
    if bytes == [0u8; 16] {
        // No OS randomness: fall back to time and process id (local use only).
        let t = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap_or_default()
            .as_nanos();
        bytes[..16].copy_from_slice(&(t ^ std::process::id() as u128).to_le_bytes());
    }
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// The evaluation machinery of a run: threads, or a service with workers.
pub struct Evaluators {
    pub execution: run::Execution,
    runtime: Option<tokio::runtime::Runtime>,
    service: Option<cluster::Service>,
    locals: Option<cluster::LocalWorkers>,
    dashboard: Option<(crate::dashboard::Dashboard, Option<tokio::runtime::Runtime>)>,
}

impl ExecArgs {
    /// The local worker processes to start: `--workers`, or one per core.
    pub fn local_workers(&self) -> usize {
        self.workers
            .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
    }
}

/// Stops the run after its round on the first Ctrl-C or SIGTERM. A
/// second signal quits at once, unless it comes within 2 s of the first:
/// schedulers (SLURM's scancel, systemd) signal the master and its job
/// script together, and the script passes it on.
fn stop_on_signal(stop: std::sync::Arc<std::sync::atomic::AtomicBool>) -> Result<()> {
    let first = std::sync::OnceLock::<std::time::Instant>::new();
    ctrlc::set_handler(move || {
        let since = *first.get_or_init(std::time::Instant::now);
        if stop.swap(true, std::sync::atomic::Ordering::SeqCst) {
            if since.elapsed() > std::time::Duration::from_secs(2) {
                std::process::exit(130);
            }
            return;
        }
        eprintln!("\nstopping after this round (press again to quit at once)");
    })
    .context("installing the Ctrl-C / SIGTERM handler")
}

impl ExecArgs {
    /// Refuses what cannot work before anything starts: a public address
    /// without a token, or no workers at all.
    fn check(&self) -> Result<()> {
        if let Some(listen) = self.listen
            && !listen.ip().is_loopback()
            && self.token.as_deref().unwrap_or("").is_empty()
        {
            anyhow::bail!(
                "refusing to serve {listen} without a token: anyone who can reach it could join the run. \
                 Give --token (or PULVINUS_TOKEN) and pass the same to the workers"
            );
        }
        anyhow::ensure!(
            self.local_workers() > 0 || self.listen.is_some(),
            "--workers 0 needs --listen, or nothing will evaluate"
        );
        Ok(())
    }

    /// Where the master listens, and with which certificate.
    fn listen(&self) -> cluster::Listen {
        cluster::Listen {
            public: self.listen,
            tls: self
                .tls_cert
                .clone()
                .zip(self.tls_key.clone())
                .map(|(cert, key)| cluster::TlsFiles { cert, key }),
        }
    }

    /// How remote workers join, said when the master serves them.
    fn say_how_to_join(&self, address: std::net::SocketAddr) {
        let tls = self.tls_cert.is_some();
        eprintln!(
            "serving workers at {address} (worker --master {}://<this host>:{} --token …{})",
            if tls { "https" } else { "http" },
            address.port(),
            if tls {
                " --tls-ca <the certificate's CA>"
            } else {
                ""
            }
        );
    }
}

impl Evaluators {
    /// Threads (`--threads`), or the gRPC service with its local workers.
    pub fn start(args: &ExecArgs) -> Result<Self> {
        if let Some(address) = args.dashboard {
            crate::dashboard::check_listen(address, args.token.as_deref())?;
        }
        let mut execution = run::Execution::default();
        stop_on_signal(execution.stop.clone())?;
        if let Some(t) = args.threads {
            anyhow::ensure!(t >= 1, "--threads must be at least 1");
            execution.backend = std::sync::Arc::new(crate::evolve::backend::Threads(t));
            return Ok(Evaluators {
                execution,
                runtime: None,
                service: None,
                locals: None,
                dashboard: None,
            });
        }
        args.check()?;
        let local = args.local_workers();
        let token = args
            .token
            .clone()
            .filter(|t| !t.is_empty())
            .unwrap_or_else(random_token);
        let runtime = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(2)
            .enable_all()
            .build()?;
        let service = runtime.block_on(cluster::serve(args.listen(), token.clone()))?;
        let url = format!("http://{}", service.local_address);
        let locals = if local > 0 {
            let _guard = runtime.enter();
            Some(cluster::LocalWorkers::start(local, &url, &token)?)
        } else {
            None
        };
        if let Some(address) = service.public_address {
            args.say_how_to_join(address);
        }
        execution.backend = std::sync::Arc::new(crate::evolve::backend::Cluster::new(
            runtime.handle().clone(),
            service.scheduler.clone(),
        ));
        Ok(Evaluators {
            execution,
            runtime: Some(runtime),
            service: Some(service),
            locals,
            dashboard: None,
        })
    }

    /// Serves the dashboard of the runs under `roots` if `--dashboard`
    /// asks for it, on the service's runtime (or a small one of its own
    /// when evaluations run on threads), with the workers the scheduler
    /// knows.
    pub fn show_dashboard(&mut self, args: &ExecArgs, roots: Vec<PathBuf>) -> Result<()> {
        let Some(address) = args.dashboard else {
            return Ok(());
        };
        let own = match &self.runtime {
            Some(_) => None,
            None => Some(
                tokio::runtime::Builder::new_multi_thread()
                    .worker_threads(1)
                    .enable_all()
                    .build()?,
            ),
        };
        let handle = own
            .as_ref()
            .or(self.runtime.as_ref())
            .expect("a runtime")
            .handle()
            .clone();
        let scheduler = self.service.as_ref().map(|s| s.scheduler.clone());
        let sources = crate::dashboard::Sources::new(roots, scheduler);
        let dashboard =
            crate::dashboard::Dashboard::start(&handle, address, args.token.clone(), sources)?;
        eprintln!("dashboard at {}", dashboard.url());
        self.dashboard = Some((dashboard, own));
        Ok(())
    }

    /// Stops the workers and the service: for good if `run_over`, else
    /// remote workers keep trying to reconnect (a restarted master, as
    /// under compose or systemd, finds them again).
    pub fn stop(mut self, run_over: bool) {
        if let Some((dashboard, own)) = self.dashboard.take() {
            dashboard.stop();
            drop(own);
        }
        if let Some(runtime) = self.runtime {
            runtime.block_on(async {
                if let Some(locals) = &self.locals {
                    locals.begin_stop();
                }
                if let Some(service) = self.service {
                    service.stop(run_over).await;
                }
                if let Some(locals) = self.locals {
                    locals.stop().await;
                }
            });
        }
    }
}
