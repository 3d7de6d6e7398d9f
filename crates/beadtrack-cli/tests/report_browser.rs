//! The HTML report in a real browser: headless Chromium loads the page from
//! disk, and the test reads back the DOM and a screenshot. It needs Debian's
//! `chromium` (`.ci/run` installs it), so it is `#[ignore]`d in a plain
//! `cargo test`; run it with `cargo test -p beadtrack-cli --test report_browser -- --ignored`.
//! Without a browser it fails and says so: it never passes silently.
#![allow(clippy::unwrap_used, clippy::panic)] // tests

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn beadtrack(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_beadtrack")).args(args).current_dir(repo()).output().unwrap()
}

/// The browser: `$BEADTRACK_CHROMIUM`, or the first of the usual names on the PATH.
fn chromium() -> PathBuf {
    if let Some(p) = std::env::var_os("BEADTRACK_CHROMIUM") {
        return PathBuf::from(p);
    }
    let path = std::env::var_os("PATH").unwrap_or_default();
    for name in ["chromium", "chromium-browser", "google-chrome", "chrome"] {
        for dir in std::env::split_paths(&path) {
            let p = dir.join(name);
            if p.is_file() {
                return p;
            }
        }
    }
    panic!(
        "no Chromium found: install Debian's `chromium` package (apt-get install chromium) or set BEADTRACK_CHROMIUM"
    );
}

/// Runs headless Chromium with the flags of a clean, offline, sandbox-free session.
fn browse(profile: &Path, extra: &[&str], page: &Path) -> Output {
    let url = format!("file://{}", page.canonicalize().unwrap().display());
    let out = Command::new(chromium())
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--no-first-run",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--hide-scrollbars",
        ])
        .arg(format!("--user-data-dir={}", profile.display()))
        .args(extra)
        .arg(url)
        .output()
        .unwrap();
    assert!(out.status.success(), "chromium failed: {}", String::from_utf8_lossy(&out.stderr));
    out
}

#[test]
#[ignore = "needs Chromium; .ci/run installs it and runs this test"]
fn the_report_renders_in_chromium_with_its_plots_table_and_frames() {
    let tmp = tempfile::tempdir().unwrap();
    let run = tmp.path().join("run");
    let out = beadtrack(&["track", "--tracker", "thesis", "--report", "-q", "--out", run.to_str().unwrap()]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let page = run.join("report.html");

    // The DOM after load: the parsed page, with its inline SVG plots.
    let dom = browse(&tmp.path().join("profile-dom"), &["--dump-dom"], &page);
    let dom = String::from_utf8_lossy(&dom.stdout);
    let svgs = dom.matches("<svg").count();
    assert!(svgs >= 3, "{svgs} SVG plots in the DOM");
    assert!(dom.matches("<polyline").count() + dom.matches("<path").count() >= 3, "plot lines");
    assert!(dom.contains("<table class=\"summary\">") && dom.contains("<table class=\"timings\">"));
    assert!(dom.contains("Offset per image") && dom.contains("Annotated frames"));
    assert!(dom.matches("<img").count() >= 4, "frames in the strip");

    // The screenshot: a page with content, and the dark IR frames drawn.
    let shot = tmp.path().join("report.png");
    browse(
        &tmp.path().join("profile-shot"),
        &["--window-size=1280,3600", &format!("--screenshot={}", shot.display())],
        &page,
    );
    let img = image::open(&shot).unwrap().to_luma8();
    assert_eq!((img.width(), img.height()), (1280, 3600));
    let n = f64::from(img.width() * img.height());
    let not_white = img.pixels().filter(|p| p.0[0] < 235).count() as f64 / n;
    let dark = img.pixels().filter(|p| p.0[0] < 60).count() as f64 / n;
    let mean = img.pixels().map(|p| f64::from(p.0[0])).sum::<f64>() / n;
    let sd = (img.pixels().map(|p| (f64::from(p.0[0]) - mean).powi(2)).sum::<f64>() / n).sqrt();
    assert!(not_white > 0.08, "a nearly blank page: {:.1} % not white", 100.0 * not_white);
    assert!(dark > 0.12, "the frames did not render: {:.1} % dark", 100.0 * dark);
    assert!(sd > 25.0, "a flat page: sd {sd:.1}");
    // Kept for the README (docs/img/report.png is a copy of the top of it).
    let keep = repo().join("target/report-screenshot.png");
    std::fs::copy(&shot, &keep).unwrap();
    eprintln!(
        "screenshot {}: {:.0} % not white, {:.0} % dark, sd {sd:.0}; {svgs} SVG plots",
        keep.display(),
        100.0 * not_white,
        100.0 * dark
    );
}
