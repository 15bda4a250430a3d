//! Pages in a real browser: Debian's chromium, headless (the test script
//! installs it). Dumps of the DOM after the page's scripts ran,
//! screenshots decoded to pixels, and the console messages it logged.

use std::path::Path;

/// The window every page is opened in unless a test asks otherwise.
pub const WINDOW: (u32, u32) = (900, 760);

/// A screenshot: width, height and RGBA rows.
pub type Image = (u32, u32, Vec<u8>);

/// Runs chromium on `url` in a `window`-sized window with `args` (its
/// console messages go to stderr), after letting the page run for 3 s of
/// virtual time.
pub fn chromium(args: &[&str], url: &str, window: (u32, u32)) -> std::process::Output {
    std::process::Command::new("chromium")
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--hide-scrollbars",
            "--enable-logging=stderr",
            "--v=0",
            "--virtual-time-budget=3000",
        ])
        .arg(format!("--window-size={},{}", window.0, window.1))
        .args(args)
        .arg(url)
        .output()
        .expect("running chromium (deploy/ci/install-test-deps.sh installs it)")
}

/// The URL of a file on disk, with a `fragment` ("" or "#…").
pub fn file_url(page: &Path, fragment: &str) -> String {
    format!("file://{}{fragment}", page.display())
}

/// What the page's scripts logged to the console (errors among them:
/// chromium logs "Uncaught …" there), from chromium's stderr.
pub fn console_messages(out: &std::process::Output) -> Vec<String> {
    String::from_utf8_lossy(&out.stderr)
        .lines()
        .filter(|l| l.contains(":CONSOLE"))
        .map(str::to_owned)
        .collect()
}

/// The DOM after the page ran; panics if it logged anything to the console.
pub fn dom(url: &str, window: (u32, u32)) -> String {
    let out = chromium(&["--dump-dom"], url, window);
    let logged = console_messages(&out);
    assert!(
        logged.is_empty(),
        "{url} logged to the console: {logged:#?}"
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// A screenshot of `url`, written to `dir/name` and decoded.
pub fn screenshot(dir: &Path, url: &str, name: &str, window: (u32, u32)) -> Image {
    let png = dir.join(name);
    let out = chromium(&[&format!("--screenshot={}", png.display())], url, window);
    assert!(
        png.exists(),
        "chromium wrote no screenshot: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let logged = console_messages(&out);
    assert!(
        logged.is_empty(),
        "{url} logged to the console: {logged:#?}"
    );
    let decoder = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(&png).unwrap()));
    let mut reader = decoder.read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut buf).unwrap();
    let rgba: Vec<u8> = match info.color_type {
        png::ColorType::Rgba => buf[..info.buffer_size()].to_vec(),
        png::ColorType::Rgb => buf[..info.buffer_size()]
            .chunks(3)
            .flat_map(|c| [c[0], c[1], c[2], 255])
            .collect(),
        other => panic!("screenshot colour type {other:?}"),
    };
    (info.width, info.height, rgba)
}

/// Pixels that differ between two images of the same size inside the
/// rectangle `x`, `y` (pixel ranges, clipped to the image).
pub fn differing(a: &Image, b: &Image, x: std::ops::Range<u32>, y: std::ops::Range<u32>) -> usize {
    assert_eq!((a.0, a.1), (b.0, b.1));
    let w = a.0 as usize;
    let xs = x.start.min(a.0)..x.end.min(a.0);
    (y.start.min(a.1)..y.end.min(a.1))
        .flat_map(|y| xs.clone().map(move |x| (y as usize * w + x as usize) * 4))
        .filter(|&i| a.2[i..i + 3] != b.2[i..i + 3])
        .count()
}

/// The value of attribute `name` on the first element that has it, in a
/// dumped DOM.
pub fn attribute<'d>(dom: &'d str, name: &str) -> Option<&'d str> {
    let key = format!(" {name}=\"");
    let start = dom.find(&key)? + key.len();
    dom[start..].find('"').map(|end| &dom[start..start + end])
}
