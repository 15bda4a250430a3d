//! The gRPC health check a master serves, asked from the client side
//! (`master health`, container health checks).

use anyhow::{Context, Result};
use std::time::Duration;

/// Whether the master at `url` answers its health check as serving within
/// `timeout`: `Ok(())` if it does, the reason if not.
pub async fn check(url: &str, timeout: Duration) -> Result<()> {
    let ask = async {
        let channel = tonic::transport::Endpoint::from_shared(url.to_owned())?
            .connect()
            .await?;
        let mut client = tonic_health::pb::health_client::HealthClient::new(channel);
        let reply = client
            .check(tonic_health::pb::HealthCheckRequest {
                service: "pulvinus.v1.Master".into(),
            })
            .await?;
        anyhow::Ok(reply.into_inner().status)
    };
    let status = tokio::time::timeout(timeout, ask)
        .await
        .map_err(|_| anyhow::anyhow!("no answer from {url} in {} s", timeout.as_secs()))?
        .with_context(|| format!("no master answering at {url}"))?;
    let serving = tonic_health::pb::health_check_response::ServingStatus::Serving as i32;
    anyhow::ensure!(status == serving, "{url} is not serving (status {status})");
    Ok(())
}
