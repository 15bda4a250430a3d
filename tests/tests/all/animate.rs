//! `master animate` as a user opens it: the page in a real browser
//! (Debian's chromium, headless), and the GIF decoded frame by frame.

use crate::browser::{self, Image};
use pulvinus_tests::{master, run, run_ok};
use std::path::{Path, PathBuf};

/// The episode a page carries, read back from the page.
fn episode_of(page: &str) -> serde_json::Value {
    let start = page
        .find(r#"<script type="application/json" id="episode">"#)
        .expect("the episode is inlined");
    let json = &page[start..];
    let json = &json[json.find('>').unwrap() + 1..json.find("</script>").unwrap()];
    serde_json::from_str(&json.replace("<\\/", "</")).expect("the episode is JSON")
}

/// How far any robot box moved between steps `a` and `b`, m.
fn moved(episode: &serde_json::Value, a: usize, b: usize) -> f64 {
    let boxes = |k: usize| episode["steps"][k]["boxes"].as_array().unwrap().clone();
    boxes(a)
        .iter()
        .zip(boxes(b))
        .map(|(p, q)| {
            (0..3)
                .map(|i| (p[i].as_f64().unwrap() - q[i].as_f64().unwrap()).powi(2))
                .sum::<f64>()
                .sqrt()
        })
        .fold(0.0, f64::max)
}

/// A random genome whose robot visibly moves between 0.5 s and 3 s in the
/// stationary environment (the light stands still there, so a change of
/// the picture is the robot's), with its page.
fn moving_robot(dir: &Path) -> (PathBuf, String, serde_json::Value) {
    for seed in 0..60 {
        let genome = dir.join(format!("g{seed}.json"));
        run_ok(
            master()
                .args(["genome", "random", "--seed", &seed.to_string(), "--out"])
                .arg(&genome),
        );
        let page = dir.join(format!("g{seed}.html"));
        run_ok(
            master()
                .arg("animate")
                .arg(&genome)
                .args(["--env", "stationary", "-o"])
                .arg(&page),
        );
        let text = std::fs::read_to_string(&page).unwrap();
        let episode = episode_of(&text);
        if moved(&episode, 10, 60) > 0.02 {
            return (genome, text, episode);
        }
    }
    panic!("no random genome of 60 moves");
}

#[test]
fn the_page_plays_the_episode_in_a_browser() {
    let dir = tempfile::tempdir().unwrap();
    let (genome, text, episode) = moving_robot(dir.path());
    // Self-contained: nothing fetched from anywhere.
    for remote in ["src=\"http", "href=\"http", "<script src", "<link"] {
        assert!(!text.contains(remote), "the page refers to {remote}…");
    }
    // Every control step, and the readout is the run's own: the light so far
    // at the last step is the evaluation's light.
    let steps = episode["steps"].as_array().unwrap();
    assert_eq!(steps.len(), 100);
    let last = steps.last().unwrap();
    let evaluated: serde_json::Value = serde_json::from_str(&run_ok(
        master()
            .arg("evaluate")
            .arg(&genome)
            .args(["--env", "stationary"]),
    ))
    .unwrap();
    for part in ["light", "fitness"] {
        let want = evaluated["evaluation"][part].as_f64().unwrap();
        assert!(
            (last[part].as_f64().unwrap() - want).abs() < 1e-9,
            "readout {part} {} against the evaluation's {want}",
            last[part]
        );
    }
    let page = dir.path().join("robot.html");
    std::fs::write(&page, &text).unwrap();
    // It loads and draws with no script error, and logs nothing.
    let dom = browser::dom(&browser::file_url(&page, "#t=0.5"), browser::WINDOW);
    assert!(
        dom.contains("data-status=\"ok\""),
        "the page did not draw: {}",
        &dom[..dom.len().min(400)]
    );
    // Two times apart differ in the canvas, where the robot moved; the
    // same time twice does not.
    let shot = |fragment: &str, name: &str| -> Image {
        browser::screenshot(
            dir.path(),
            &browser::file_url(&page, fragment),
            name,
            browser::WINDOW,
        )
    };
    let early = shot("#t=0.5", "early.png");
    let again = shot("#t=0.5", "again.png");
    let late = shot("#t=3", "late.png");
    let canvas = 80..700;
    assert_eq!(
        browser::differing(&early, &again, 0..u32::MAX, canvas.clone()),
        0,
        "the same time draws the same"
    );
    let changed = browser::differing(&early, &late, 0..u32::MAX, canvas);
    assert!(
        changed > 200,
        "only {changed} pixels of the canvas changed as the robot moved"
    );
}

#[test]
fn the_gif_has_a_frame_per_control_step() {
    let dir = tempfile::tempdir().unwrap();
    let (genome, _, episode) = moving_robot(dir.path());
    let gif = dir.path().join("robot.gif");
    run_ok(
        master()
            .arg("animate")
            .arg(&genome)
            .args(["--env", "stationary", "-o"])
            .arg(&gif),
    );
    let mut options = gif::DecodeOptions::new();
    options.set_color_output(gif::ColorOutput::RGBA);
    let mut decoder = options
        .read_info(std::fs::File::open(&gif).unwrap())
        .unwrap();
    assert_eq!((decoder.width(), decoder.height()), (400, 400));
    let mut frames = vec![];
    while let Some(frame) = decoder.read_next_frame().unwrap() {
        assert_eq!(frame.delay, 5, "a control period of 50 ms");
        frames.push(frame.buffer.to_vec());
    }
    assert_eq!(frames.len(), episode["steps"].as_array().unwrap().len());
    assert_ne!(frames[10], frames[60], "the robot moved between them");
    // A file that is neither is refused, naming what to give.
    let bad = run(master()
        .arg("animate")
        .arg(&genome)
        .args(["-o", "robot.mp4"]));
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains(".html or .gif"));
}
