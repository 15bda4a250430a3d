//! Serving the master: the loopback port for local workers, the public
//! one (over TLS when given) for remote workers, gRPC health checking on
//! both, and the sweep that drops workers whose heartbeats stop.

use super::scheduler::Scheduler;
use super::service::WorkService;
use anyhow::{Context, Result};
use pulvinus_proto::MAX_MESSAGE_BYTES;
use pulvinus_proto::v1::master_server::MasterServer;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;
use tokio::sync::watch;

/// A running master service.
pub struct Service {
    pub scheduler: Scheduler,
    /// The loopback address local workers dial (plain gRPC).
    pub local_address: SocketAddr,
    /// The address remote workers dial, if the master serves them.
    pub public_address: Option<SocketAddr>,
    shutdown: watch::Sender<bool>,
    servers: Vec<tokio::task::JoinHandle<()>>,
}

/// A certificate and its private key (PEM files) for serving over TLS.
#[derive(Clone, Debug)]
pub struct TlsFiles {
    pub cert: PathBuf,
    pub key: PathBuf,
}

/// Where the master listens: always on a loopback port for its own local
/// workers, and at `public` (over TLS when given) for remote ones.
#[derive(Clone, Debug, Default)]
pub struct Listen {
    pub public: Option<SocketAddr>,
    pub tls: Option<TlsFiles>,
}

async fn spawn_server(
    listen: SocketAddr,
    service: &WorkService,
    health: tonic_health::pb::health_server::HealthServer<
        impl tonic_health::pb::health_server::Health,
    >,
    tls: Option<tonic::transport::ServerTlsConfig>,
    mut shutdown: watch::Receiver<bool>,
) -> Result<(SocketAddr, tokio::task::JoinHandle<()>)> {
    let listener = tokio::net::TcpListener::bind(listen)
        .await
        .with_context(|| format!("binding {listen}"))?;
    let address = listener.local_addr()?;
    let service = MasterServer::new(service.clone())
        .max_decoding_message_size(MAX_MESSAGE_BYTES)
        .max_encoding_message_size(MAX_MESSAGE_BYTES);
    let mut builder = tonic::transport::Server::builder();
    if let Some(tls) = tls {
        builder = builder.tls_config(tls).context("configuring TLS")?;
    }
    // Small messages both ways: without TCP_NODELAY, Nagle's algorithm and
    // delayed ACKs hold tasks and results back by milliseconds.
    let incoming = tonic::transport::server::TcpIncoming::from(listener).with_nodelay(Some(true));
    let server = tokio::spawn(async move {
        let result = builder
            .add_service(health)
            .add_service(service)
            .serve_with_incoming_shutdown(incoming, async move {
                let _ = shutdown.wait_for(|stop| *stop).await;
            })
            .await;
        if let Err(e) = result {
            tracing::error!("gRPC server on {address} stopped: {e}");
        }
    });
    Ok((address, server))
}

/// Serves the Work stream and gRPC health checking.
pub async fn serve(listen: Listen, token: String) -> Result<Service> {
    let scheduler = Scheduler::new();
    let work = WorkService {
        scheduler: scheduler.clone(),
        token: Arc::new(token),
    };
    let (health_reporter, health_service) = tonic_health::server::health_reporter();
    health_reporter
        .set_serving::<MasterServer<Scheduler>>()
        .await;
    let (shutdown, shutdown_rx) = watch::channel(false);
    let loopback = SocketAddr::from(([127, 0, 0, 1], 0));
    let (local_address, local) = spawn_server(
        loopback,
        &work,
        health_service.clone(),
        None,
        shutdown_rx.clone(),
    )
    .await?;
    let mut servers = vec![local];
    let mut public_address = None;
    if let Some(public) = listen.public {
        let tls = match &listen.tls {
            Some(files) => {
                let read = |p: &PathBuf| {
                    std::fs::read(p).with_context(|| format!("reading {}", p.display()))
                };
                let identity =
                    tonic::transport::Identity::from_pem(read(&files.cert)?, read(&files.key)?);
                Some(tonic::transport::ServerTlsConfig::new().identity(identity))
            }
            None => None,
        };
        let secure = tls.is_some();
        let (address, server) =
            spawn_server(public, &work, health_service, tls, shutdown_rx).await?;
        tracing::info!(%address, tls = secure, "master listening for remote workers");
        public_address = Some(address);
        servers.push(server);
    }
    let sweeper = scheduler.clone();
    tokio::spawn(async move {
        let mut tick = tokio::time::interval(Duration::from_secs(1));
        loop {
            tick.tick().await;
            sweeper.sweep();
        }
    });
    Ok(Service {
        scheduler,
        local_address,
        public_address,
        shutdown,
        servers,
    })
}

impl Service {
    /// Says goodbye to the workers and stops serving: for good if the
    /// run is over, else so that they reconnect to a restarted master.
    pub async fn stop(self, run_over: bool) {
        self.scheduler.shutdown(
            if run_over {
                "the run is over"
            } else {
                "the master is stopping before the run is over"
            },
            run_over,
        );
        tokio::time::sleep(Duration::from_millis(100)).await;
        let _ = self.shutdown.send(true);
        for server in self.servers {
            let _ = tokio::time::timeout(Duration::from_secs(2), server).await;
        }
    }
}
