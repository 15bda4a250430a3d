//! The live dashboard: one page, served over HTTP (axum, on the master's
//! tokio runtime), that shows runs as they go and after: the best and mean
//! fitness curves, evaluations/s and the time left, the workers, and the
//! best robot so far, animated. `master run --dashboard ADDR` serves the
//! run it makes; `master serve DIR…` serves finished runs and experiments
//! (or runs another master is writing).
//!
//! - [`view`]: what the page shows, read from the run directories and the
//!   scheduler;
//! - here: the routes, the token, starting and stopping.
//!
//! The page polls `GET /api/status` and `GET /api/curve?run=…&after=…`
//! every second (a poll answers in a millisecond and needs no connection
//! held open); `GET /robot?run=…` is the best robot's animation page, made
//! by `master animate`'s code. On loopback it is open, as local workers'
//! port is; on any other address it needs the token, given once as
//! `?token=…` (kept in a cookie for the session) or as
//! `Authorization: Bearer …`.

pub mod view;

use anyhow::{Context, Result};
use axum::extract::{Query, Request, State};
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::middleware::Next;
use axum::response::{Html, IntoResponse, Json, Response};
use axum::routing::get;
use serde::Deserialize;
use std::net::SocketAddr;
use std::sync::Arc;
pub use view::Sources;

/// The page and its script.
const PAGE: &str = include_str!("page.html");
const SCRIPT: &str = include_str!("dashboard.js");

/// The cookie that keeps a valid token for the session.
const COOKIE: &str = "pulvinus_dashboard";

struct App {
    sources: Sources,
    token: Option<String>,
}

/// A running dashboard; it stops when dropped or stopped.
pub struct Dashboard {
    pub address: SocketAddr,
    shutdown: Option<tokio::sync::oneshot::Sender<()>>,
    served: Option<tokio::task::JoinHandle<()>>,
    runtime: tokio::runtime::Handle,
}

/// Refuses what must not start: an address off loopback without a token.
pub fn check_listen(listen: SocketAddr, token: Option<&str>) -> Result<()> {
    if !listen.ip().is_loopback() && token.unwrap_or("").is_empty() {
        anyhow::bail!(
            "refusing to serve the dashboard at {listen} without a token: anyone who can reach it could read the run. \
             Give --token (or PULVINUS_TOKEN), or serve it on 127.0.0.1"
        );
    }
    Ok(())
}

impl Dashboard {
    /// Serves the dashboard of `sources` at `listen` on `runtime`. Off
    /// loopback, requests must carry `token`.
    pub fn start(
        runtime: &tokio::runtime::Handle,
        listen: SocketAddr,
        token: Option<String>,
        sources: Sources,
    ) -> Result<Dashboard> {
        check_listen(listen, token.as_deref())?;
        let token = token.filter(|t| !t.is_empty() && !listen.ip().is_loopback());
        let listener = runtime
            .block_on(tokio::net::TcpListener::bind(listen))
            .with_context(|| format!("listening for the dashboard at {listen}"))?;
        let address = listener.local_addr()?;
        let app = Arc::new(App { sources, token });
        let router = axum::Router::new()
            .route("/", get(page))
            .route("/dashboard.js", get(script))
            .route("/api/status", get(status))
            .route("/api/curve", get(curve))
            .route("/robot", get(robot))
            .layer(axum::middleware::from_fn_with_state(app.clone(), guard))
            .with_state(app);
        let (shutdown, stopped) = tokio::sync::oneshot::channel::<()>();
        let served = runtime.spawn(async move {
            let serving = axum::serve(listener, router).with_graceful_shutdown(async move {
                let _ = stopped.await;
            });
            if let Err(e) = serving.await {
                tracing::error!("the dashboard stopped: {e}");
            }
        });
        Ok(Dashboard {
            address,
            shutdown: Some(shutdown),
            served: Some(served),
            runtime: runtime.clone(),
        })
    }

    /// The address to open in a browser.
    pub fn url(&self) -> String {
        format!("http://{}/", self.address)
    }

    /// Stops serving; requests in flight finish first.
    pub fn stop(mut self) {
        self.halt();
    }

    fn halt(&mut self) {
        if let Some(shutdown) = self.shutdown.take() {
            let _ = shutdown.send(());
        }
        if let Some(served) = self.served.take() {
            let runtime = self.runtime.clone();
            // Not from inside the runtime (a drop there would block it).
            if tokio::runtime::Handle::try_current().is_err() {
                let _ = runtime.block_on(async {
                    tokio::time::timeout(std::time::Duration::from_secs(5), served).await
                });
            }
        }
    }
}

impl Drop for Dashboard {
    fn drop(&mut self) {
        self.halt();
    }
}

/// The token a request carries: in its query, its cookie or its
/// Authorization header.
fn presented<'r>(headers: &'r HeaderMap, query: Option<&'r str>) -> Vec<&'r str> {
    let mut found = vec![];
    if let Some(query) = query {
        found.extend(query.split('&').filter_map(|kv| kv.strip_prefix("token=")));
    }
    for cookies in headers.get_all(header::COOKIE) {
        if let Ok(cookies) = cookies.to_str() {
            found.extend(
                cookies
                    .split(';')
                    .filter_map(|c| c.trim().strip_prefix(COOKIE)?.strip_prefix('=')),
            );
        }
    }
    if let Some(bearer) = headers
        .get(header::AUTHORIZATION)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.strip_prefix("Bearer "))
    {
        found.push(bearer.trim());
    }
    found
}

/// Lets a request through if the dashboard needs no token or it carries
/// the right one; one that came with `?token=` gets the cookie.
async fn guard(State(app): State<Arc<App>>, request: Request, next: Next) -> Response {
    let Some(token) = &app.token else {
        return next.run(request).await;
    };
    let by_query = request
        .uri()
        .query()
        .is_some_and(|q| q.split('&').any(|kv| kv.starts_with("token=")));
    let valid = presented(request.headers(), request.uri().query())
        .iter()
        .any(|t| crate::cluster::service::constant_time_eq(t.as_bytes(), token.as_bytes()));
    if !valid {
        return (
            StatusCode::UNAUTHORIZED,
            "this dashboard needs its token: open it as http://HOST:PORT/?token=… \
             (the master's --token or PULVINUS_TOKEN)\n",
        )
            .into_response();
    }
    let mut response = next.run(request).await;
    if by_query
        && let Ok(cookie) = HeaderValue::from_str(&format!(
            "{COOKIE}={token}; HttpOnly; SameSite=Strict; Path=/"
        ))
    {
        response.headers_mut().append(header::SET_COOKIE, cookie);
    }
    response
}

async fn page() -> Html<&'static str> {
    Html(PAGE)
}

async fn script() -> impl IntoResponse {
    (
        [(header::CONTENT_TYPE, "text/javascript; charset=utf-8")],
        SCRIPT,
    )
}

/// Runs blocking reads (SQLite, files, a simulation) off the runtime's
/// threads; an error is a 500 naming it.
async fn blocking<T: Send + 'static>(
    work: impl FnOnce() -> Result<T> + Send + 'static,
) -> Result<T, (StatusCode, String)> {
    match tokio::task::spawn_blocking(work).await {
        Ok(Ok(value)) => Ok(value),
        Ok(Err(e)) => Err((StatusCode::INTERNAL_SERVER_ERROR, format!("{e:#}\n"))),
        Err(e) => Err((StatusCode::INTERNAL_SERVER_ERROR, format!("{e}\n"))),
    }
}

async fn status(State(app): State<Arc<App>>) -> Result<Json<view::Status>, (StatusCode, String)> {
    blocking(move || Ok(app.sources.status())).await.map(Json)
}

#[derive(Deserialize)]
struct CurveQuery {
    run: String,
    #[serde(default)]
    after: u64,
}

fn no_run(name: &str) -> (StatusCode, String) {
    (
        StatusCode::NOT_FOUND,
        format!("no run called {name:?} here\n"),
    )
}

async fn curve(
    State(app): State<Arc<App>>,
    Query(q): Query<CurveQuery>,
) -> Result<Json<view::Curve>, (StatusCode, String)> {
    let name = q.run.clone();
    blocking(move || app.sources.curve(&q.run, q.after))
        .await?
        .map(Json)
        .ok_or_else(|| no_run(&name))
}

#[derive(Deserialize)]
struct RobotQuery {
    run: String,
}

async fn robot(
    State(app): State<Arc<App>>,
    Query(q): Query<RobotQuery>,
) -> Result<Html<String>, (StatusCode, String)> {
    let name = q.run.clone();
    match blocking(move || app.sources.robot(&q.run)).await? {
        Some(page) => Ok(Html(page.as_ref().clone())),
        None => Err((
            StatusCode::NOT_FOUND,
            format!("no best robot of {name:?} yet\n"),
        )),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_token_is_found_in_the_query_the_cookie_or_the_header() {
        let mut headers = HeaderMap::new();
        headers.insert(
            header::COOKIE,
            HeaderValue::from_static("other=1; pulvinus_dashboard=abc"),
        );
        headers.insert(
            header::AUTHORIZATION,
            HeaderValue::from_static("Bearer xyz"),
        );
        assert_eq!(
            presented(&headers, Some("run=a&token=q1")),
            vec!["q1", "abc", "xyz"]
        );
        assert!(presented(&HeaderMap::new(), None).is_empty());
        // A cookie whose name only starts like ours is not ours.
        let mut other = HeaderMap::new();
        other.insert(
            header::COOKIE,
            HeaderValue::from_static("pulvinus_dashboard_old=abc"),
        );
        assert!(presented(&other, None).is_empty());
    }

    #[test]
    fn off_loopback_needs_a_token() {
        let public: SocketAddr = "0.0.0.0:8080".parse().unwrap();
        let local: SocketAddr = "127.0.0.1:8080".parse().unwrap();
        let e = check_listen(public, None).unwrap_err().to_string();
        assert!(e.contains("without a token"), "{e}");
        assert!(check_listen(public, Some("")).is_err());
        assert!(check_listen(public, Some("s")).is_ok());
        assert!(check_listen(local, None).is_ok());
    }
}
