//! The dashboard as a user opens it: `master run --dashboard` followed in
//! a real browser while the run goes (the curve grows between two
//! screenshots, the workers are listed live, the best robot is animated),
//! and `master serve` over finished runs, with its token off loopback.

use crate::browser;
use pulvinus_tests::committed as evaluations;
use pulvinus_tests::{master, run_ok, spawn_announcing};
use std::io::{Read, Write};
use std::path::Path;
use std::time::{Duration, Instant};

/// A desktop window: the chart beside the robot.
const DESKTOP: (u32, u32) = (1200, 1000);

/// One HTTP/1.1 GET on loopback: the status code, the head and the body.
fn get(port: u16, path: &str, headers: &[&str]) -> (u16, String, String) {
    let mut stream = std::net::TcpStream::connect(("127.0.0.1", port)).unwrap();
    stream
        .set_read_timeout(Some(Duration::from_secs(60)))
        .unwrap();
    let mut request = format!("GET {path} HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\n");
    for h in headers {
        request.push_str(h);
        request.push_str("\r\n");
    }
    request.push_str("\r\n");
    stream.write_all(request.as_bytes()).unwrap();
    let mut answer = String::new();
    stream.read_to_string(&mut answer).unwrap();
    let (head, body) = answer.split_once("\r\n\r\n").unwrap_or((&answer, ""));
    let code = head
        .split_whitespace()
        .nth(1)
        .and_then(|c| c.parse().ok())
        .unwrap_or(0);
    (code, head.to_owned(), body.to_owned())
}

/// Waits until the run in `dir` has committed at least `n` evaluations.
fn wait_for_evaluations(dir: &Path, n: u64) {
    let deadline = Instant::now() + Duration::from_secs(300);
    while evaluations(dir) < n {
        assert!(
            Instant::now() < deadline,
            "the run did not reach {n} evaluations"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
}

/// The chart's box on the page (CSS pixels, the same as the screenshot's
/// at a device scale of 1), as the page reports it.
fn chart_box(dom: &str) -> (std::ops::Range<u32>, std::ops::Range<u32>) {
    let b: Vec<u32> = browser::attribute(dom, "data-chart-box")
        .expect("the page reports its chart's box")
        .split(',')
        .map(|v| v.parse().unwrap())
        .collect();
    (b[0]..b[0] + b[2], b[1]..b[1] + b[3])
}

fn points(dom: &str) -> u64 {
    browser::attribute(dom, "data-points")
        .expect("the chart says how many points it drew")
        .parse()
        .unwrap()
}

#[test]
fn the_dashboard_follows_a_run_in_a_browser() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let (mut child, port, log) = spawn_announcing(
        master()
            .args(["run", "--workers", "2", "--evaluations", "46000", "--out"])
            .arg(&out)
            .args(["--dashboard", "127.0.0.1:0"]),
        "dashboard at ",
    );
    let url = format!("http://127.0.0.1:{port}/");
    wait_for_evaluations(&out, 92 * 2);
    let first = browser::dom(&url, DESKTOP);
    assert!(first.contains("data-status=\"ok\""), "{first}");
    let shot_first = browser::screenshot(dir.path(), &url, "first.png", DESKTOP);
    // The workers, live from the scheduler.
    for seen in ["local-0", "local-1", "last heard", "connected"] {
        assert!(first.contains(seen), "no {seen:?} in the workers table");
    }
    // The best robot, animated from its own page.
    let src = browser::attribute(&first, "src")
        .filter(|s| s.starts_with("robot?run="))
        .expect("the robot's frame")
        .replace("&amp;", "&");
    let (code, _, robot) = get(port, &format!("/{src}"), &[]);
    assert_eq!(code, 200);
    assert!(
        robot.contains(r#"id="episode""#),
        "the robot page plays an episode"
    );
    // Later in the run, the curve has grown.
    let at_first = evaluations(&out);
    wait_for_evaluations(&out, at_first + 92 * 4);
    let second = browser::dom(&url, DESKTOP);
    let shot_second = browser::screenshot(dir.path(), &url, "second.png", DESKTOP);
    assert!(
        points(&second) >= points(&first) + 3,
        "the curve had {} points, then {}",
        points(&first),
        points(&second)
    );
    let (x, y) = chart_box(&first);
    assert_eq!(
        (x.clone(), y.clone()),
        chart_box(&second),
        "the layout held still"
    );
    let changed = browser::differing(&shot_first, &shot_second, x, y);
    assert!(changed > 100, "only {changed} pixels of the chart changed");
    // The run stops as it always does; the dashboard with it.
    let pid = child.id().to_string();
    run_ok(std::process::Command::new("kill").args(["-TERM", &pid]));
    let status = child.wait().unwrap();
    assert!(status.success(), "{status}: {:?}", log.lock().unwrap());
    assert!(std::net::TcpStream::connect(("127.0.0.1", port)).is_err());
}

#[test]
fn serve_shows_finished_runs_and_needs_its_token_off_loopback() {
    let dir = tempfile::tempdir().unwrap();
    let grid = dir.path().join("grid");
    for (name, seed) in [("a", "0"), ("b", "1")] {
        run_ok(
            master()
                .args([
                    "run",
                    "--threads",
                    "1",
                    "--evaluations",
                    "120",
                    "--population",
                    "20",
                ])
                .args(["--seed", seed, "--out"])
                .arg(grid.join(name)),
        );
    }
    // Off loopback without a token: refused before it listens.
    let refused = master()
        .arg("serve")
        .arg(&grid)
        .args(["--listen", "0.0.0.0:0"])
        .env_remove("PULVINUS_TOKEN")
        .output()
        .unwrap();
    assert!(!refused.status.success());
    assert!(String::from_utf8_lossy(&refused.stderr).contains("without a token"));
    let (mut child, port, _) = spawn_announcing(
        master()
            .arg("serve")
            .arg(&grid)
            .args(["--listen", "0.0.0.0:0", "--token", "s3cret"]),
        "dashboard at ",
    );
    let (code, _, body) = get(port, "/api/status", &[]);
    assert_eq!(code, 401, "{body}");
    assert!(body.contains("needs its token"));
    assert_eq!(get(port, "/", &["Authorization: Bearer wrong"]).0, 401);
    let (code, head, _) = get(port, "/?token=s3cret", &[]);
    assert_eq!(code, 200);
    assert!(head.contains("pulvinus_dashboard=s3cret"), "{head}");
    let (code, _, body) = get(port, "/api/status", &["Cookie: pulvinus_dashboard=s3cret"]);
    assert_eq!(code, 200);
    let status: serde_json::Value = serde_json::from_str(&body).unwrap();
    let runs = status["runs"].as_array().unwrap();
    assert_eq!(runs.len(), 2);
    for run in runs {
        assert_eq!(run["status"], "complete");
        assert_eq!(run["evaluations"], 120);
        assert!(run["eta_seconds"].is_null());
    }
    assert_eq!(
        status["stored_workers"][0]["name"], "local",
        "who made the evaluations"
    );
    let bearer = ["Authorization: Bearer s3cret"];
    let (code, _, body) = get(port, "/api/curve?run=a&after=0", &bearer);
    assert_eq!(code, 200);
    let curve: serde_json::Value = serde_json::from_str(&body).unwrap();
    let rounds = curve["points"].as_array().unwrap();
    assert_eq!(rounds.len(), 6, "one point per round of 20");
    assert_eq!(rounds.last().unwrap()[0], 120);
    // Only runs it found are answered: no path leaves the directories.
    assert_eq!(get(port, "/api/curve?run=../a", &bearer).0, 404);
    assert_eq!(get(port, "/robot?run=/etc", &bearer).0, 404);
    let _ = child.kill();
    let _ = child.wait();
    // On loopback no token is asked; in a browser the page draws both runs,
    // at a phone's width too, and logs nothing.
    let (mut child, port, _) = spawn_announcing(
        master()
            .arg("serve")
            .arg(&grid)
            .args(["--listen", "127.0.0.1:0"]),
        "dashboard at ",
    );
    let url = format!("http://127.0.0.1:{port}/");
    for window in [DESKTOP, (400, 1400)] {
        let dom = browser::dom(&url, window);
        assert!(dom.contains("data-status=\"ok\""), "{dom}");
        assert!(dom.contains("<td>a</td>") && dom.contains("<td>b</td>"));
        assert_eq!(points(&dom), 6);
    }
    let _ = child.kill();
    let _ = child.wait();
}
