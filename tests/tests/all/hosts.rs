//! A cluster of hosts on a private network: the master in one network
//! namespace and a worker "host" in each of three others, each host on its
//! own veth link, connecting over TLS with a token, as machines on a
//! cluster's network do. Mid-run one host's link is cut: its task is
//! requeued and the run goes on; the link comes back and the host's worker
//! rejoins. The run's evaluations are those of the same run in one process.
//!
//! It makes namespaces and links, so it needs root: it is `#[ignore]`d in
//! a plain `cargo test` and run by `deploy/ci/test.sh` (as root) with
//! `--ignored`. Everything it makes is named after its process id and
//! removed when it ends, whatever the outcome.

use pulvinus_tests::deterministic_rows as rows;
use pulvinus_tests::{Log, Reaped, binary, committed, master, run_ok, spawn_logged, wait_for_line};
use std::io::{BufRead, BufReader, Write};
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// The run: the paper's moving light, long enough to cut a link and
/// bring it back while it goes.
const RUN: [&str; 9] = [
    "run",
    "--env",
    "moving",
    "--evaluations",
    "5520",
    "--population",
    "92",
    "--seed",
    "5",
];

/// The master's options here: remote workers only, on every address of
/// its namespace, with the token its workers give.
const SERVE: [&str; 6] = [
    "--workers",
    "0",
    "--listen",
    "0.0.0.0:50051",
    "--token",
    "t0ken",
];

/// The private test network: link k is 10.231.k.0/30, the master 10.231.k.1
/// and host k 10.231.k.2.
const SUBNET: &str = "10.231";

fn ip(args: &[&str]) {
    let out = Command::new("ip")
        .args(args)
        .output()
        .expect("running ip (iproute2)");
    assert!(
        out.status.success(),
        "ip {}: {} (this test needs root: run it through deploy/ci/test.sh)",
        args.join(" "),
        String::from_utf8_lossy(&out.stderr).trim()
    );
}

/// The namespaces and links of one test, removed on drop, with any
/// per-namespace /etc files (`ip netns exec` mounts /etc/netns/NS/F over
/// /etc/F).
struct Network {
    master: String,
    hosts: Vec<String>,
}

impl Network {
    /// A master namespace and `hosts` host namespaces, named after the
    /// test (`tag`, a letter: tests run at once) and the process.
    fn new(tag: char, hosts: usize) -> Network {
        let id = std::process::id() % 100_000;
        let net = Network {
            master: format!("pvm{tag}{id}"),
            hosts: (1..=hosts).map(|k| format!("pvh{tag}{k}-{id}")).collect(),
        };
        ip(&["netns", "add", &net.master]);
        ip(&["-n", &net.master, "link", "set", "lo", "up"]);
        for (k, host) in net.hosts.iter().enumerate().map(|(k, h)| (k + 1, h)) {
            ip(&["netns", "add", host]);
            ip(&["-n", host, "link", "set", "lo", "up"]);
            let (m_end, h_end) = (net.master_end(k), format!("pvh{tag}{k}-{id}e"));
            ip(&[
                "link",
                "add",
                &m_end,
                "netns",
                &net.master,
                "type",
                "veth",
                "peer",
                "name",
                &h_end,
                "netns",
                host,
            ]);
            ip(&[
                "-n",
                &net.master,
                "addr",
                "add",
                &format!("{SUBNET}.{k}.1/30"),
                "dev",
                &m_end,
            ]);
            ip(&[
                "-n",
                host,
                "addr",
                "add",
                &format!("{SUBNET}.{k}.2/30"),
                "dev",
                &h_end,
            ]);
            ip(&["-n", &net.master, "link", "set", &m_end, "up"]);
            ip(&["-n", host, "link", "set", &h_end, "up"]);
        }
        net
    }

    /// The master's end of host k's link.
    fn master_end(&self, k: usize) -> String {
        format!("{}l{k}", self.master)
    }

    /// Cuts host k's link at the master's end, or brings it back.
    fn set_link(&self, k: usize, up: bool) {
        ip(&[
            "-n",
            &self.master,
            "link",
            "set",
            &self.master_end(k),
            if up { "up" } else { "down" },
        ]);
    }

    /// Writes namespace `ns`'s own /etc/`file`, seen by what it runs.
    fn etc(ns: &str, file: &str, text: &str) {
        let dir = Path::new("/etc/netns").join(ns);
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join(file), text).unwrap();
    }

    /// A command run in namespace `ns`.
    fn command(ns: &str, program: &Path) -> Command {
        let mut c = Command::new("ip");
        c.args(["netns", "exec", ns]).arg(program);
        c
    }
}

impl Drop for Network {
    fn drop(&mut self) {
        // Deleting a namespace deletes its links; processes in it are
        // killed by the test before.
        for ns in self.hosts.iter().chain([&self.master]) {
            let _ = Command::new("ip").args(["netns", "del", ns]).status();
            let _ = std::fs::remove_dir_all(Path::new("/etc/netns").join(ns));
        }
    }
}

/// Kills a child when dropped (a failing assertion leaves none running).
/// Starts `cmd` with its stderr collected into a log.
fn logged(mut cmd: Command) -> (Reaped, Log) {
    spawn_logged(&mut cmd)
}

fn wait_until(what: &str, within: Duration, done: impl Fn() -> bool) {
    let deadline = Instant::now() + within;
    while !done() {
        assert!(
            Instant::now() < deadline,
            "{what} did not happen within {within:?}"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
}

fn joins(log: &Log, name: &str) -> usize {
    let tag = format!("worker=\"{name}\"");
    log.lock()
        .unwrap()
        .iter()
        .filter(|l| l.contains("worker joined") && l.contains(&tag))
        .count()
}

#[test]
#[ignore = "needs root for network namespaces: deploy/ci/test.sh runs it"]
fn a_cluster_of_hosts_survives_a_cut_link() {
    let dir = tempfile::tempdir().unwrap();
    let whole = dir.path().join("whole");
    run_ok(
        master()
            .args(RUN)
            .args(["--threads", "2", "--out"])
            .arg(&whole),
    );

    let net = Network::new('c', 3);
    let key = rcgen::generate_simple_self_signed(vec!["master.test".to_string()]).unwrap();
    let (cert, private) = (dir.path().join("cert.pem"), dir.path().join("key.pem"));
    std::fs::write(&cert, key.cert.pem()).unwrap();
    std::fs::write(&private, key.signing_key.serialize_pem()).unwrap();
    let out = dir.path().join("cluster");
    let mut cmd = Network::command(&net.master, &binary("master"));
    cmd.args(RUN)
        .args(SERVE)
        .arg("--tls-cert")
        .arg(&cert)
        .arg("--tls-key")
        .arg(&private)
        .arg("--out")
        .arg(&out);
    let (mut master_process, log) = logged(cmd);
    let mut workers = vec![];
    for (k, host) in net.hosts.iter().enumerate().map(|(k, h)| (k + 1, h)) {
        let mut cmd = Network::command(host, &binary("worker"));
        cmd.args(["--master", &format!("https://{SUBNET}.{k}.1:50051")])
            .args(["--tls-domain", "master.test", "--token", "t0ken"])
            .arg("--tls-ca")
            .arg(&cert)
            .args(["--name", &format!("host{k}"), "--retry-seconds", "120"])
            // At least 20 ms an evaluation: the run after the cut lasts
            // longer than the master takes to notice it (a 10 s heartbeat
            // timeout) and the worker to come back, however fast the
            // machine is.
            .env("PULVINUS_FAULT_DELAY_MS", "20");
        workers.push(logged(cmd));
    }
    for k in 1..=3 {
        let name = format!("host{k}");
        assert!(
            wait_for_line(&log, Duration::from_secs(60), |l| l
                .contains("worker joined")
                && l.contains(&format!("worker=\"{name}\""))),
            "{name} did not join over TLS: {:?}",
            log.lock().unwrap()
        );
    }
    wait_until("two rounds of the run", Duration::from_secs(300), || {
        committed(&out) >= 184
    });
    net.set_link(2, false);
    let cut_at = committed(&out);
    assert!(cut_at < 5520, "the run ended before the link was cut");
    assert!(
        wait_for_line(&log, Duration::from_secs(60), |l| l.contains("worker lost")
            && l.contains("worker=\"host2\"")),
        "the master did not notice the cut link: {:?}",
        log.lock().unwrap()
    );
    wait_until(
        "two more rounds without host 2",
        Duration::from_secs(120),
        || committed(&out) >= cut_at + 2 * 92,
    );
    net.set_link(2, true);
    wait_until("host 2 rejoining", Duration::from_secs(120), || {
        joins(&log, "host2") >= 2
    });
    let rejoined_at = committed(&out);
    assert!(rejoined_at < 5520, "the run ended before host 2 came back");
    let status = {
        let deadline = Instant::now() + Duration::from_secs(600);
        loop {
            if let Some(status) = master_process.try_wait().unwrap() {
                break status;
            }
            assert!(Instant::now() < deadline, "the run did not finish");
            std::thread::sleep(Duration::from_millis(100));
        }
    };
    assert!(
        status.success(),
        "the master: {status}: {:?}",
        log.lock().unwrap()
    );
    assert_eq!(
        rows(&out),
        rows(&whole),
        "the cluster's run is the one-process run"
    );
    // Each host's worker made some of the run, host 2 after its return too.
    let csv = std::fs::read_to_string(out.join("evaluations.csv")).unwrap();
    let by = |name: &str| {
        csv.lines()
            .filter(|l| l.split(',').nth(16) == Some(name))
            .count()
    };
    for k in 1..=3 {
        assert!(by(&format!("host{k}")) > 0, "host{k} evaluated nothing");
    }
    let late_host2 = csv
        .lines()
        .skip(1)
        .filter(|l| {
            let f: Vec<&str> = l.split(',').collect();
            f[16] == "host2" && f[0].parse::<u64>().unwrap() >= rejoined_at
        })
        .count();
    assert!(late_host2 > 0, "host 2 did no work after it rejoined");
    eprintln!(
        "link of host 2 cut at {cut_at} evaluations, back and rejoined by {rejoined_at}; {} rows identical",
        csv.lines().count() - 1
    );
    drop(workers);
}

/// A name server that takes queries and never answers, as one whose
/// queries are lost: it prints a line once it listens.
const SILENT_NAME_SERVER: &str = "import socket
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
s.bind(('0.0.0.0', 53))
print('listening', flush=True)
while True:
    s.recvfrom(512)
    print('query', flush=True)
";

/// A worker whose first lookup of the master's name hangs (its query lost,
/// as in a compose network whose name server reloads while the master's
/// container restarts) gives up on that dial and dials again, finding the
/// master at once, instead of waiting out the resolver (30 s here, 40 s in
/// podman's network: a short resumed run was over before such a worker
/// came back).
#[test]
#[ignore = "needs root for network namespaces: deploy/ci/test.sh runs it"]
fn a_worker_whose_name_lookup_hangs_dials_again() {
    let dir = tempfile::tempdir().unwrap();
    let net = Network::new('d', 1);
    let host = &net.hosts[0];
    let mut silent = Command::new("ip");
    silent
        .args(["netns", "exec", &net.master, "python3", "-c"])
        .arg(SILENT_NAME_SERVER)
        .stdout(Stdio::piped());
    let mut silent = Reaped(silent.spawn().expect("python3 for the silent name server"));
    let mut said = BufReader::new(silent.0.stdout.take().unwrap());
    let mut listening = String::new();
    said.read_line(&mut listening).unwrap();
    assert_eq!(listening.trim(), "listening", "the silent name server");
    // Each query it swallows, as it comes.
    let queries: Log = Default::default();
    let heard = queries.clone();
    std::thread::spawn(move || {
        for line in said.lines().map_while(Result::ok) {
            heard.lock().unwrap().push(line);
        }
    });
    // The host asks only the silent server, and waits for it as long as
    // glibc allows; its hosts file does not name the master yet.
    Network::etc(
        host,
        "resolv.conf",
        &format!("nameserver {SUBNET}.1.1\noptions timeout:30 attempts:1\n"),
    );
    Network::etc(host, "hosts", "127.0.0.1 localhost\n");

    let mut cmd = Network::command(&net.master, &binary("master"));
    cmd.args(["run", "--evaluations", "920", "--seed", "1"])
        .args(SERVE)
        .arg("--out")
        .arg(dir.path().join("run"));
    let (_master, master_log) = logged(cmd);
    assert!(
        wait_for_line(&master_log, Duration::from_secs(60), |l| l
            .contains("listening for remote workers")),
        "the master did not listen: {:?}",
        master_log.lock().unwrap()
    );
    let mut cmd = Network::command(host, &binary("worker"));
    cmd.args(["--master", "http://pulvinus-master.test:50051"])
        .args([
            "--token",
            "t0ken",
            "--name",
            "host1",
            "--retry-seconds",
            "120",
        ]);
    let started = Instant::now();
    let (_worker, worker_log) = logged(cmd);
    // Once the first lookup is under way, at the silent server, the name
    // is made known (in place: the file is mounted in the namespace).
    assert!(
        wait_for_line(&queries, Duration::from_secs(30), |l| l == "query"),
        "the worker's lookup never reached the name server; its log: {:?}",
        worker_log.lock().unwrap()
    );
    std::fs::OpenOptions::new()
        .append(true)
        .open(Path::new("/etc/netns").join(host).join("hosts"))
        .unwrap()
        .write_all(format!("{SUBNET}.1.1 pulvinus-master.test\n").as_bytes())
        .unwrap();
    assert!(
        wait_for_line(&master_log, Duration::from_secs(20), |l| l
            .contains("worker joined")
            && l.contains("worker=\"host1\"")),
        "the worker did not join within 20 s of its hanging lookup; its log: {:?}",
        worker_log.lock().unwrap()
    );
    let joined_after = started.elapsed();
    assert!(
        worker_log
            .lock()
            .unwrap()
            .iter()
            .any(|l| l.contains("looking up its name included")),
        "the worker joined without its first dial giving up: {:?}",
        worker_log.lock().unwrap()
    );
    eprintln!("the worker gave up its hanging lookup and joined after {joined_after:.1?}");
}
