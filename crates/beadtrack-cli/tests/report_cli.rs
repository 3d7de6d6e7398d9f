//! End-to-end tests of the HTML report (`report`, `track --report`,
//! `eval --report`) and of the CLI conventions: exit codes, `--version`,
//! completions, `--show-default-config`, `-q` and `-v`.
#![allow(clippy::unwrap_used, clippy::panic)] // tests

use std::path::PathBuf;
use std::process::{Command, Output};

use base64::Engine as _;

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn beadtrack(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_beadtrack")).args(args).current_dir(repo()).output().unwrap()
}

fn ok(out: &Output) -> String {
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8_lossy(&out.stdout).into_owned()
}

fn count(hay: &str, needle: &str) -> usize {
    hay.matches(needle).count()
}

/// The embedded PNGs of a page, decoded.
fn images(html: &str) -> Vec<image::RgbImage> {
    html.split("src=\"data:image/png;base64,")
        .skip(1)
        .map(|rest| {
            let b64 = &rest[..rest.find('"').unwrap()];
            let bytes = base64::engine::general_purpose::STANDARD.decode(b64).unwrap();
            image::load_from_memory(&bytes).unwrap().to_rgb8()
        })
        .collect()
}

/// Checks what every report page must be: one self-contained file.
fn assert_self_contained(html: &str) {
    assert!(html.starts_with("<!DOCTYPE html>"));
    assert!(html.trim_end().ends_with("</html>"));
    assert!(!html.contains("<script"), "no scripts");
    for attr in ["src=\"http", "href=\"http", "src='http", "url(http", "@import"] {
        assert!(!html.contains(attr), "an external reference: {attr}");
    }
}

#[test]
fn track_report_has_every_section_with_plots_frames_and_notes() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("run");
    let out = beadtrack(&["track", "--tracker", "thesis", "--report", "--out", dir.to_str().unwrap()]);
    let stdout = ok(&out);
    assert!(stdout.contains(&format!("report: {}", dir.join("report.html").display())), "{stdout}");
    let html = std::fs::read_to_string(dir.join("report.html")).unwrap();
    assert_self_contained(&html);
    for id in ["summary", "offsets", "track", "frames", "timings", "notes", "config"] {
        assert!(html.contains(&format!("<h2 id=\"{id}\">")), "section {id}");
    }
    // Offsets, track and timing plots, inline.
    assert!(count(&html, "<svg") >= 3, "{}", count(&html, "<svg"));
    assert!(html.contains("1 mm"), "the 1 mm guide line");
    assert!(html.contains("true bead axis") && html.contains("targets"));
    // The thesis's seq1a mean beside ours.
    assert!(html.contains("<td>0.46</td>"));
    // The thesis tracker stops on a small increment: the note says so.
    assert!(html.contains("small_increment") || html.contains("small increment"));
    // The stage timings table names the stages.
    assert!(html.contains(">canny<") && html.contains(">median<"));
    // The config used is shown.
    assert!(html.contains("[detect.crop]"));
    // Annotated frames: each wider than the frame by its legend panel, and
    // with the thesis tracker's red zone tinted in the later frames.
    let imgs = images(&html);
    assert!(imgs.len() >= 4, "{} frames in the strip", imgs.len());
    let log = std::fs::read_to_string(dir.join("log.jsonl")).unwrap();
    assert!(imgs.len() <= 8 && imgs.len() <= log.lines().count());
    for img in &imgs {
        assert!(img.width() > 2 * 246 && img.height() >= 400, "{}x{}", img.width(), img.height());
    }
    let reddish = |img: &image::RgbImage| img.pixels().filter(|p| p.0[0] > 150 && p.0[1] < 120 && p.0[2] < 120).count();
    assert!(imgs.iter().skip(1).any(|i| reddish(i) > 2000), "a red zone somewhere in the strip");
    // Rewriting the report elsewhere gives the same page apart from the timings.
    let other = tmp.path().join("again.html");
    ok(&beadtrack(&["report", dir.to_str().unwrap(), "-o", other.to_str().unwrap(), "--frames", "3"]));
    let again = std::fs::read_to_string(&other).unwrap();
    assert_eq!(images(&again).len(), 3);
}

#[test]
fn a_cut_off_log_is_reported_up_to_its_last_whole_line() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("run");
    ok(&beadtrack(&["track", "--json", "--out", dir.to_str().unwrap()]));
    let log = dir.join("log.jsonl");
    let text = std::fs::read_to_string(&log).unwrap();
    std::fs::write(&log, &text[..text.len() - 200]).unwrap();
    ok(&beadtrack(&["report", dir.to_str().unwrap()]));
    let html = std::fs::read_to_string(dir.join("report.html")).unwrap();
    assert!(html.contains("is cut off"), "the note on the cut line");
    // A line cut in the middle of the log is an error naming the line.
    let mut lines: Vec<&str> = text.lines().collect();
    lines[3] = &lines[3][..40];
    std::fs::write(&log, lines.join("\n") + "\n").unwrap();
    let out = beadtrack(&["report", dir.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("line 4"), "{}", String::from_utf8_lossy(&out.stderr));
}

#[test]
fn report_on_a_folder_that_is_no_run_is_a_clear_error() {
    let tmp = tempfile::tempdir().unwrap();
    let out = beadtrack(&["report", tmp.path().to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("neither a run directory") && err.contains("beadtrack track"), "{err}");
}

#[test]
fn eval_report_has_the_table_plots_and_start_frames_of_each_scenario() {
    let tmp = tempfile::tempdir().unwrap();
    let out_dir = tmp.path().join("eval");
    let o = out_dir.to_str().unwrap();
    let args =
        ["eval", "--seeds", "1", "--scenarios", "seq1a,seq2a", "--trackers", "beadtrack", "--out", o, "--report"];
    let stdout = ok(&beadtrack(&args));
    assert!(stdout.contains("report.html"), "{stdout}");
    let html = std::fs::read_to_string(out_dir.join("report.html")).unwrap();
    assert_self_contained(&html);
    assert!(html.contains("<h3>seq1a</h3>") && html.contains("<h3>seq2a</h3>"));
    assert!(html.contains("<td>3.43</td>"), "the thesis's seq2a mean");
    // Two offset plots, two track plots, the timing bars.
    assert!(count(&html, "<svg") >= 5, "{}", count(&html, "<svg"));
    assert_eq!(images(&html).len(), 2);
    assert!(out_dir.join("config.toml").is_file());
}

#[test]
fn exit_codes_version_and_completions() {
    // 2: usage.
    assert_eq!(beadtrack(&["track", "--no-such-flag"]).status.code(), Some(2));
    assert_eq!(beadtrack(&[]).status.code(), Some(2));
    // 1: an error, named.
    let out = beadtrack(&["detect", "no/such/file.png"]);
    assert_eq!(out.status.code(), Some(1));
    let v = ok(&beadtrack(&["--version"]));
    assert_eq!(v.trim(), format!("beadtrack {}", env!("CARGO_PKG_VERSION")));
    let bash = ok(&beadtrack(&["completions", "bash"]));
    assert!(bash.contains("_beadtrack()") && bash.contains("report") && bash.contains("--scenario"));
    let zsh = ok(&beadtrack(&["completions", "zsh"]));
    assert!(zsh.starts_with("#compdef beadtrack"));
    let fish = ok(&beadtrack(&["completions", "fish"]));
    assert!(fish.contains("complete -c beadtrack"));
    assert_eq!(beadtrack(&["completions", "tcsh"]).status.code(), Some(2));
}

#[test]
fn default_configs_print_and_parse() {
    let detect = ok(&beadtrack(&["--show-default-config"]));
    assert_eq!(detect, std::fs::read_to_string(repo().join("configs/default.toml")).unwrap());
    let track = ok(&beadtrack(&["--show-default-config", "track"]));
    assert!(track.contains("[beadtrack]") && track.contains("[detect.crop]"));
    let reference = ok(&beadtrack(&["config-reference"]));
    assert_eq!(reference, std::fs::read_to_string(repo().join("docs/config.md")).unwrap());
}

#[test]
fn quiet_and_verbose_set_what_goes_to_stderr() {
    let tmp = tempfile::tempdir().unwrap();
    let run = |flags: &[&str], name: &str| {
        let dir = tmp.path().join(name);
        let out = beadtrack(&[&["track", "--out", dir.to_str().unwrap()], flags].concat());
        assert!(out.status.success());
        (String::from_utf8_lossy(&out.stdout).into_owned(), String::from_utf8_lossy(&out.stderr).into_owned())
    };
    let (stdout, stderr) = run(&[], "plain");
    assert!(stdout.contains("seq1a (seed 0)"));
    assert!(stderr.contains("tracking seq1a"), "{stderr}");
    assert!(!stderr.contains("offset_mm"), "no per-frame lines by default");
    let (stdout_q, stderr_q) = run(&["-q"], "quiet");
    assert_eq!(stdout_q.lines().next(), stdout.lines().next(), "results still on stdout");
    assert!(stderr_q.is_empty(), "{stderr_q}");
    let (_, stderr_v) = run(&["-v"], "verbose");
    assert!(count(&stderr_v, "offset_mm") >= 30, "a debug line per frame: {}", &stderr_v[..stderr_v.len().min(400)]);
    assert_eq!(beadtrack(&["track", "-q", "-v"]).status.code(), Some(2));
}

#[test]
fn detect_overlays_carry_a_legend_and_a_scale_bar() {
    let tmp = tempfile::tempdir().unwrap();
    let ov = tmp.path().join("ov");
    let sample = "data/samples/weld_320x256_0_u16.png";
    ok(&beadtrack(&["detect", "--overlay", ov.to_str().unwrap(), "--mm-per-px", "0.1", sample]));
    let img = image::open(ov.join("weld_320x256_0_u16.overlay.png")).unwrap().to_rgb8();
    // 320 px, doubled, and the panel.
    assert!(img.width() > 640, "{}", img.width());
    let panel_text = (640..img.width())
        .flat_map(|x| (0..img.height()).map(move |y| (x, y)))
        .filter(|&(x, y)| img.get_pixel(x, y).0 == [255, 255, 255])
        .count();
    assert!(panel_text > 500, "legend text: {panel_text}");
    let bad = beadtrack(&["detect", "--overlay", ov.to_str().unwrap(), "--mm-per-px", "-1", sample]);
    assert_eq!(bad.status.code(), Some(2));
}
