//! `beadtrack report`: a self-contained static HTML page for a run directory
//! (`beadtrack track`) or an eval directory (`beadtrack eval`). It shows what
//! thesis chapter 5 and Appendix A show (the offsets per image with 1, 2 and
//! 5 mm guides, the results table beside the thesis's figures) and what the
//! thesis did not: the track on the plate in mm, annotated frames (Figure 16's
//! markers, the red zone of section 4.2.3, the target, the true axis),
//! per-stage timings, the config, and a note on every rejection, robot-link
//! event and the stop. No scripts and no network: plots are inline SVG and
//! frames are PNG data URIs, so the one file can be mailed or archived.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, Result, bail};
use base64::Engine as _;
use beadtrack_core::{AnyFrame, Point2, Pose};
use beadtrack_sim::Simulator;
use beadtrack_track::Calibration;
use beadtrack_track::run::Step;
use beadtrack_vision::Detector;
use clap::Args;
use serde_json::Value;

use crate::overlay;
use crate::plot::{self, TrackPlot};
use crate::track::{JobConfig, ThesisFigures, TrackerArg, thesis_figures};

#[derive(Debug, Args)]
#[command(after_help = "Examples:
  beadtrack report target/runs/seq1a-seed0          writes target/runs/seq1a-seed0/report.html
  beadtrack report target/eval -o eval-report.html
  beadtrack track --report                          a run and its report in one go
  beadtrack eval --report

The page is one HTML file with no scripts and no network access: plots are
inline SVG, frames are embedded PNGs. Open it in any browser. Stage timings
are measured again, on this machine, when the report is written.")]
pub struct ReportArgs {
    /// A run directory (from `beadtrack track`) or an eval directory (from `beadtrack eval`).
    #[arg(value_name = "DIR")]
    dir: PathBuf,
    /// Output file (default: DIR/report.html).
    #[arg(short = 'o', long, value_name = "FILE")]
    output: Option<PathBuf>,
    /// Annotated frames in the strip (run reports).
    #[arg(long, value_name = "N", default_value_t = 8, value_parser = clap::value_parser!(u32).range(1..=200))]
    frames: u32,
}

/// Runs `beadtrack report`.
pub fn run(a: ReportArgs) -> Result<ExitCode> {
    let path = write(&a.dir, a.output.as_deref(), a.frames as usize)?;
    println!("report: {}", path.display());
    Ok(ExitCode::SUCCESS)
}

/// Writes the report of a run or eval directory; returns its path.
pub fn write(dir: &Path, output: Option<&Path>, strip: usize) -> Result<PathBuf> {
    let html = if dir.join("log.jsonl").is_file() {
        run_report(dir, strip)?
    } else if dir.join("eval.json").is_file() {
        eval_report(dir)?
    } else {
        bail!(
            "{} is neither a run directory (no log.jsonl) nor an eval directory (no eval.json); \
             make one with `beadtrack track --out DIR` or `beadtrack eval --out DIR`",
            dir.display()
        );
    };
    let path = output.map(Path::to_path_buf).unwrap_or_else(|| dir.join("report.html"));
    // Written whole, then renamed: a reader never sees half a page.
    let tmp = path.with_extension("html.tmp");
    std::fs::write(&tmp, html).with_context(|| format!("cannot write {}", tmp.display()))?;
    std::fs::rename(&tmp, &path).with_context(|| format!("cannot write {}", path.display()))?;
    Ok(path)
}

/// HTML text escaping.
fn esc(s: &str) -> String {
    let mut o = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => o.push_str("&amp;"),
            '<' => o.push_str("&lt;"),
            '>' => o.push_str("&gt;"),
            '"' => o.push_str("&quot;"),
            '\'' => o.push_str("&#39;"),
            c => o.push(c),
        }
    }
    o
}

const STYLE: &str = "body{font-family:system-ui,sans-serif;margin:24px auto;max-width:1100px;color:#222;padding:0 16px}
h1{font-size:1.6em;margin-bottom:0}h2{border-bottom:1px solid #ccc;padding-bottom:4px;margin-top:2em}
.sub{color:#666;margin-top:4px}table{border-collapse:collapse;margin:8px 0}
td,th{border:1px solid #ccc;padding:3px 8px;text-align:right}th{background:#f2f2f2}
td.l,th.l{text-align:left}.ok{color:#1a7f37}.bad{color:#c62828}
.strip{display:flex;flex-wrap:wrap;gap:10px}.strip figure{margin:0}.strip img{max-width:520px;border:1px solid #999}
figcaption{font-size:.85em;color:#444}pre{background:#f7f7f7;border:1px solid #ddd;padding:8px;overflow:auto;font-size:.85em}
.plot svg{max-width:100%;height:auto}";

/// An HTML page under construction.
struct Page {
    s: String,
}

impl Page {
    fn new(title: &str, subtitle: &str) -> Page {
        let mut s = String::new();
        let _ = write!(
            s,
            "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>{}</title>\
             <meta name=\"generator\" content=\"beadtrack {}\"><style>{STYLE}</style></head><body>\n\
             <h1>{}</h1><p class=\"sub\">{}</p>\n",
            esc(title),
            env!("CARGO_PKG_VERSION"),
            esc(title),
            esc(subtitle)
        );
        Page { s }
    }

    fn h2(&mut self, id: &str, t: &str) {
        let _ = writeln!(self.s, "<h2 id=\"{id}\">{}</h2>", esc(t));
    }

    fn p(&mut self, t: &str) {
        let _ = writeln!(self.s, "<p>{}</p>", esc(t));
    }

    /// A table; cells are escaped text, a leading `l:` left-aligns a cell.
    fn table(&mut self, class: &str, head: &[&str], rows: &[Vec<String>]) {
        let cell = |tag: &str, c: &str| match c.strip_prefix("l:") {
            Some(t) => format!("<{tag} class=\"l\">{}</{tag}>", esc(t)),
            None => format!("<{tag}>{}</{tag}>", esc(c)),
        };
        let _ = write!(self.s, "<table class=\"{class}\"><tr>");
        for h in head {
            self.s.push_str(&cell("th", h));
        }
        self.s.push_str("</tr>\n");
        for r in rows {
            self.s.push_str("<tr>");
            for c in r {
                self.s.push_str(&cell("td", c));
            }
            self.s.push_str("</tr>\n");
        }
        self.s.push_str("</table>\n");
    }

    fn svg(&mut self, svg: &str) {
        let _ = writeln!(self.s, "<div class=\"plot\">{svg}</div>");
    }

    /// An image (a data URI) with a caption.
    fn figure(&mut self, alt: &str, src: &str, caption: &str) {
        let _ = writeln!(
            self.s,
            "<figure><img alt=\"{}\" src=\"{src}\"><figcaption>{}</figcaption></figure>",
            esc(alt),
            esc(caption)
        );
    }

    fn pre(&mut self, t: &str) {
        let _ = writeln!(self.s, "<pre>{}</pre>", esc(t));
    }

    fn finish(mut self) -> String {
        self.s.push_str("</body></html>\n");
        self.s
    }
}

fn png_data_uri(img: &image::RgbImage) -> Result<String> {
    let mut bytes = Vec::new();
    img.write_to(&mut std::io::Cursor::new(&mut bytes), image::ImageFormat::Png)?;
    Ok(format!("data:image/png;base64,{}", base64::engine::general_purpose::STANDARD.encode(bytes)))
}

fn mm(v: Option<f64>) -> String {
    v.filter(|v| v.is_finite()).map(|v| format!("{v:.2}")).unwrap_or_else(|| "–".into())
}

fn pct(v: Option<f64>) -> String {
    v.filter(|v| v.is_finite()).map(|v| format!("{:.0} %", 100.0 * v)).unwrap_or_else(|| "–".into())
}

/// One line of a run's log.jsonl.
struct Logged {
    step: Step,
    truth: Value,
    events: Vec<Value>,
}

/// Reads log.jsonl ([`crate::track::read_run_log`]).
fn read_log(path: &Path) -> Result<(Vec<Logged>, Option<String>)> {
    let (lines, note) = crate::track::read_run_log(path)?;
    let out = lines
        .into_iter()
        .map(|(step, v)| Logged {
            step,
            truth: v["truth"].clone(),
            events: v["robot_events"].as_array().cloned().unwrap_or_default(),
        })
        .collect();
    Ok((out, note))
}

fn read_json(path: &Path) -> Value {
    std::fs::read_to_string(path).ok().and_then(|t| serde_json::from_str(&t).ok()).unwrap_or(Value::Null)
}

/// Picks up to `n` frames for the strip: the first and last, frames with
/// rejections or a non-move action, then evenly spaced ones.
fn pick_frames(steps: &[Logged], n: usize) -> Vec<usize> {
    let len = steps.len();
    let mut pick = vec![0, len - 1];
    let notable: Vec<usize> = (0..len)
        .filter(|&i| {
            !steps[i].step.decision.rejected.is_empty()
                || steps[i].step.decision.action != beadtrack_track::Action::Move
        })
        .collect();
    let room = n.saturating_sub(2) / 2;
    let stride = notable.len().div_ceil(room.max(1)).max(1);
    pick.extend(notable.iter().step_by(stride).take(room));
    let mut k = 1;
    while pick.len() < n.min(len) && k < 4 * n {
        let mut even: Vec<usize> = (1..=k).map(|j| j * (len - 1) / (k + 1)).collect();
        pick.append(&mut even);
        pick.sort_unstable();
        pick.dedup();
        k += 1;
    }
    pick.sort_unstable();
    pick.dedup();
    if pick.len() > n {
        // Keep the first, the last and an even spread of the rest.
        let inner: Vec<usize> = pick[1..pick.len() - 1].to_vec();
        let keep = n.saturating_sub(2);
        let mut out = vec![pick[0]];
        out.extend((0..keep).map(|j| inner[j * inner.len() / keep.max(1)]));
        out.push(*pick.last().unwrap_or(&0));
        out.dedup();
        return out;
    }
    pick
}

/// The true bead axes in a frame's crop coordinates, as polylines.
fn axes_in_frame(
    sim: &Simulator,
    axes_mm: &[Vec<[f64; 2]>],
    pose: Pose,
    w: usize,
    h: usize,
    roi: (f64, f64),
) -> Vec<Vec<Point2>> {
    let margin = 4.0;
    let mut out = Vec::new();
    for axis in axes_mm {
        let mut cur: Vec<Point2> = Vec::new();
        for p in axis {
            let [u, v] = sim.plate_to_image(pose, *p);
            if u > -margin && v > -margin && u < w as f64 + margin && v < h as f64 + margin {
                cur.push(Point2::new(u - roi.0, v - roi.1));
            } else if !cur.is_empty() {
                out.push(std::mem::take(&mut cur));
            }
        }
        if cur.len() >= 2 {
            out.push(cur);
        }
    }
    out
}

/// The workobject position (mm) of a full-frame pixel in a step's frame.
fn frame_px_to_mm(cal: &Calibration, step: &Step, p: Point2) -> [f64; 2] {
    let (cx, cy) = ((step.width as f64 - 1.0) / 2.0, (step.height as f64 - 1.0) / 2.0);
    let d = cal.image_to_workobject(p.x - cx, p.y - cy, step.pose.theta_deg);
    [step.pose.x_mm + d[0], step.pose.y_mm + d[1]]
}

/// Median per stage of the detector's timings over frames, in µs.
fn median_times(samples: &[[(&'static str, f64); 11]]) -> Vec<(String, f64)> {
    if samples.is_empty() {
        return Vec::new();
    }
    (0..11)
        .map(|k| {
            let mut v: Vec<f64> = samples.iter().map(|s| s[k].1).collect();
            v.sort_by(f64::total_cmp);
            (samples[0][k].0.to_string(), 1e6 * v[v.len() / 2])
        })
        .filter(|(name, us)| *us > 0.0 || name == "total")
        .collect()
}

fn timing_section(page: &mut Page, times: &[(String, f64)], what: &str) -> Result<()> {
    page.h2("timings", "Per-stage timings");
    if times.is_empty() {
        page.p("No frame could be timed.");
        return Ok(());
    }
    page.p(&format!(
        "Median wall time per stage over {what}, one thread, measured on this machine when the report was written \
         (the machine may be shared: compare ratios, not absolute figures; `beadtrack bench` measures properly)."
    ));
    let rows: Vec<Vec<String>> = times.iter().map(|(n, us)| vec![format!("l:{n}"), format!("{us:.1}")]).collect();
    page.table("timings", &["stage", "µs"], &rows);
    let bars: Vec<(String, f64)> = times.iter().filter(|(n, _)| n != "total").cloned().collect();
    page.svg(&plot::bars_svg("median time per stage", "µs per frame", &bars)?);
    Ok(())
}

/// The summary table rows: metric, ours, the thesis's.
fn summary_rows(summary: &Value, thesis: Option<ThesisFigures>) -> Vec<Vec<String>> {
    let t = thesis.unwrap_or_default();
    let seq = if t.per_sequence { " (sequence)" } else { "" };
    let f = |k: &str| summary[k].as_f64();
    let th = |v: Option<f64>, fmt: fn(Option<f64>) -> String| match v {
        Some(_) if thesis.is_some() => format!("{}{seq}", fmt(v)),
        _ => "–".into(),
    };
    vec![
        vec!["l:images".into(), summary["images"].to_string(), t.images.map_or("–".into(), |v| format!("{v:.0}"))],
        vec![
            "l:mean offset (mm)".into(),
            mm(f("mean_offset_mm")),
            thesis.and_then(|t| t.mean_offset_mm).map_or("–".into(), |v| format!("{v:.2}")),
        ],
        vec!["l:max offset (mm)".into(), mm(f("max_offset_mm")), th(t.max_offset_mm, mm)],
        vec!["l:offsets < 1 mm".into(), pct(f("frac_below_1mm")), th(t.frac_below_1mm, pct)],
        vec!["l:offsets < 2 mm".into(), pct(f("frac_below_2mm")), th(t.frac_below_2mm, pct)],
        vec!["l:offsets < 5 mm".into(), pct(f("frac_below_5mm")), th(t.frac_below_5mm, pct)],
        vec!["l:stop".into(), format!("l:{}", summary["stop_reason"].as_str().unwrap_or("?")), "–".into()],
        vec!["l:distance to the bead's end (mm)".into(), mm(f("end_error_mm")), "–".into()],
        vec!["l:travelled (mm)".into(), mm(f("travelled_mm")), "–".into()],
    ]
}

fn run_report(dir: &Path, strip: usize) -> Result<String> {
    let (steps, cut_note) = read_log(&dir.join("log.jsonl"))?;
    let config_text = std::fs::read_to_string(dir.join("config.toml")).unwrap_or_default();
    let cfg = JobConfig::load(Some(&dir.join("config.toml")))?;
    let info = read_json(&dir.join("run.json"));
    let summary = read_json(&dir.join("summary.json"));
    let link = read_json(&dir.join("link.json"));
    let kind: TrackerArg = serde_json::from_value(info["tracker"].clone()).unwrap_or(TrackerArg::Beadtrack);
    let scenario_text = std::fs::read_to_string(dir.join("scenario.toml")).ok();
    let scenario: Option<beadtrack_sim::Scenario> = scenario_text.as_deref().and_then(|t| toml::from_str(t).ok());
    let name = info["scenario"]
        .as_str()
        .map(str::to_string)
        .or_else(|| info["plate_image"].as_str().map(|p| format!("plate image {p}")))
        .unwrap_or_else(|| dir.display().to_string());
    let cal = cfg
        .calibration
        .clone()
        .or_else(|| scenario.as_ref().map(|s| Calibration::with_scale(s.camera.mm_per_px)))
        .context("config.toml has no [calibration]")?;
    let sim = scenario.clone().map(Simulator::new);
    let axes_mm = sim.as_ref().map(|s| s.bead_axes_mm(0.25)).unwrap_or_default();
    let seed = info["seed"].as_u64().map(|s| format!(", seed {s}")).unwrap_or_default();
    let mut page = Page::new(
        &format!("beadtrack run: {name}"),
        &format!(
            "{kind:?} tracker{seed}; {} frames; run directory {}; beadtrack {}",
            steps.len(),
            dir.display(),
            info["version"].as_str().unwrap_or(env!("CARGO_PKG_VERSION"))
        )
        .to_lowercase(),
    );

    page.h2("summary", "Summary");
    page.p("Offsets are the distance from the image centre to the true bead axis, first image excluded, as in thesis chapter 5.");
    let thesis = info["scenario"].as_str().and_then(thesis_figures);
    page.table("summary", &["", "beadtrack", "thesis (2014)"], &summary_rows(&summary, thesis));
    if let Some(stop) = summary["stop"].as_object().map(|_| &summary["stop"]) {
        page.p(&format!("Stop: {}", stop_text(stop, summary["stop_reason"].as_str())));
    }

    page.h2("offsets", "Offset per image");
    let offsets: Vec<f64> = steps.iter().map(|l| l.truth["offset_mm"].as_f64().unwrap_or(f64::NAN)).collect();
    if offsets.iter().any(|v| v.is_finite()) {
        page.svg(&plot::offsets_svg(
            &format!("{name}: offset per image (thesis Appendix A)"),
            &[(&format!("{kind:?}").to_lowercase(), &offsets)],
            &[1.0, 2.0, 5.0],
        )?);
    } else {
        page.p("No ground truth: this run has no offsets (give --truth with --plate-image).");
    }

    page.h2("track", "Track on the plate");
    let centres: Vec<[f64; 2]> = steps.iter().map(|l| [l.step.pose.x_mm, l.step.pose.y_mm]).collect();
    let targets: Vec<[f64; 2]> =
        steps.iter().filter_map(|l| l.step.decision.target_px.map(|t| frame_px_to_mm(&cal, &l.step, t))).collect();
    let runs = [("this run", centres)];
    page.svg(&plot::track_svg(
        &format!("{name}: camera centres and targets (workobject mm)"),
        &TrackPlot { axes: &axes_mm, runs: &runs, targets: &targets },
    )?);
    if dir.join("path.png").is_file()
        && let Ok(img) = image::open(dir.join("path.png"))
    {
        page.figure(
            "camera path on the plate image",
            &png_data_uri(&img.to_rgb8())?,
            "The camera's path drawn on the plate image (path.png).",
        );
    }

    page.h2("frames", "Annotated frames");
    page.p("Thesis Figure 16's markers: rectangle vertex 1 green asterisk, 2 blue plus, 3 yellow square, 4 magenta \
         diamond, image centre cyan pentagram; the hull in orange, the rectangle in white, Canny edges in red. \
         Beyond the thesis: the red zone (section 4.2.3) tinted red, the target as a white cross-hair, the \
         tracker's centreline samples, and the true bead axis dashed green where it is known. Frames shown: the \
         first, the last, frames with rejections or a hold, search or stop, and an even spread of the rest.");
    let mut detector = Detector::new(kind.detect_config(&cfg)).context("the run's detection config")?;
    let frames_dir = dir.join("frames");
    page.s.push_str("<div class=\"strip\">\n");
    let mut missing = Vec::new();
    for i in pick_frames(&steps, strip) {
        let l = &steps[i];
        let path = crate::track::run_frame_path(&frames_dir, l.step.index);
        let frame = match beadtrack_io::read_frame(&path) {
            Ok(f) => f,
            Err(e) => {
                missing.push(format!("frame {}: {e}", l.step.index));
                continue;
            }
        };
        let det = detector.detect_with_stages(&frame).with_context(|| format!("{}", path.display()))?;
        let roi = (det.roi.x as f64, det.roi.y as f64);
        let to_crop = |p: Point2| Point2::new(p.x - roi.0, p.y - roi.1);
        let d = &l.step.decision;
        let zone: Vec<Point2> = d.red_zone_px.iter().map(|p| to_crop(*p)).collect();
        let centreline: Vec<Point2> = d.centerline_px.iter().map(|p| to_crop(*p)).collect();
        let truth_axis = sim
            .as_ref()
            .map(|s| axes_in_frame(s, &axes_mm, l.step.pose, frame.width(), frame.height(), roi))
            .unwrap_or_default();
        let mut caption = vec![format!("frame {} (0..{})", l.step.index, steps.len() - 1)];
        if let Some(o) = l.truth["offset_mm"].as_f64() {
            caption.push(format!("offset {o:.2} mm"));
        }
        caption.push(format!("action: {}", d.action));
        if let Some(c) = d.confidence {
            caption.push(format!("confidence {c:.2}"));
        }
        if d.swapped {
            caption.push("red zone: swapped".into());
        }
        if !d.rejected.is_empty() {
            caption.push(format!("rejected: {}", d.rejected.len()));
        }
        if !det.found {
            caption.push("no bead".into());
        }
        let ann = overlay::Annotations {
            mm_per_px: Some(cal.mm_per_px),
            red_zone: &zone,
            target: d.target_px.map(to_crop),
            centerline: &centreline,
            truth_axis: &truth_axis,
            caption: &caption,
        };
        let img = overlay::of_detector(&detector, &frame, &det, &ann);
        let mut text = format!("Frame {}: {}", l.step.index, d.action);
        if let Some(o) = l.truth["offset_mm"].as_f64() {
            let _ = write!(text, ", offset {o:.2} mm");
        }
        if !d.rejected.is_empty() {
            let _ = write!(text, "; rejected: {}", d.rejected.join("; "));
        }
        page.figure(&format!("annotated frame {}", l.step.index), &png_data_uri(&img)?, &text);
    }
    page.s.push_str("</div>\n");
    if !missing.is_empty() {
        page.p(&format!("Frames that could not be read: {}", missing.join("; ")));
    }

    // Timings over (up to 200 of) the run's frames.
    detector.set_timing(true);
    let mut samples = Vec::new();
    let every = steps.len().div_ceil(200).max(1);
    for l in steps.iter().step_by(every) {
        if let Ok(frame) = beadtrack_io::read_frame(&frames_dir.join(format!("frame_{:05}.png", l.step.index)))
            && detector.detect(&frame).is_ok()
        {
            samples.push(detector.stage_times().named());
        }
    }
    timing_section(&mut page, &median_times(&samples), &format!("{} of the run's frames", samples.len()))?;

    map_section(&mut page, &dir.join("map"))?;

    page.h2("notes", "Notes: rejections, holds, link events and the stop");
    let mut notes: Vec<Vec<String>> = Vec::new();
    if let Some(n) = &cut_note {
        notes.push(vec!["–".into(), "l:log".into(), format!("l:{n}")]);
    }
    for l in &steps {
        let d = &l.step.decision;
        let k = l.step.index.to_string();
        if !l.step.detection.found && l.step.detection.no_bead != Some(beadtrack_core::NoBeadReason::NotComputed) {
            let why = l.step.detection.no_bead.map(|r| r.to_string()).unwrap_or_default();
            notes.push(vec![k.clone(), "l:no bead".into(), format!("l:{why}")]);
        }
        for r in &d.rejected {
            notes.push(vec![k.clone(), "l:rejected".into(), format!("l:{r}")]);
        }
        if matches!(d.action, beadtrack_track::Action::Hold | beadtrack_track::Action::Search) {
            notes.push(vec![k.clone(), format!("l:{}", d.action), "l:".into()]);
        }
        if d.swapped {
            notes.push(vec![
                k.clone(),
                "l:red zone".into(),
                "l:the target pointed into the red zone; sides swapped".into(),
            ]);
        }
        for e in &l.events {
            notes.push(vec![k.clone(), "l:robot link".into(), format!("l:{}", compact(e))]);
        }
        if let Some(s) = &d.stop {
            notes.push(vec![k.clone(), "l:stop".into(), format!("l:{s}")]);
        }
    }
    if let Some(ev) = link["events"].as_array() {
        for e in ev {
            notes.push(vec!["end".into(), "l:robot link".into(), format!("l:{}", compact(e))]);
        }
    }
    if notes.is_empty() {
        page.p("Nothing to note: every frame gave a bead and a move.");
    } else {
        page.p(&format!("{} notes.", notes.len()));
        page.table("notes", &["frame", "l:kind", "l:note"], &notes);
    }
    if !link["stats"].is_null() {
        page.p("Robot link statistics (link.json):");
        page.pre(&serde_json::to_string_pretty(&link["stats"]).unwrap_or_default());
    }

    page.h2("config", "Config used");
    page.p("The job config as the run used it (config.toml in the run directory); `beadtrack replay` recomputes the run from it.");
    page.pre(&config_text);
    if let Some(t) = &scenario_text {
        page.s.push_str("<details><summary>Scenario (scenario.toml)</summary>\n");
        page.pre(t);
        page.s.push_str("</details>\n");
    }
    Ok(page.finish())
}

/// The bead map (`beadtrack map`, issue #12), when the run has one.
fn map_section(page: &mut Page, map: &Path) -> Result<()> {
    let bead = read_json(&map.join("bead.json"));
    let mosaic = read_json(&map.join("mosaic.json"));
    if bead.is_null() || mosaic.is_null() {
        return Ok(());
    }
    page.h2("map", "Bead map");
    let f = |v: &Value| v.as_f64().map_or("-".to_string(), |x| format!("{x:.1}"));
    page.p(&format!(
        "{} frames stitched into a {} x {} mm map at {} mm/px ({} registered on their overlaps); the bead found at {} of {} \
         stations, {} mm long. `beadtrack map` wrote it (map/ in the run directory). The flags are a geometry screen, not \
         a defect classification: they say where an inspector should look.",
        mosaic["frames"],
        f(&mosaic["extent_mm"][0]),
        f(&mosaic["extent_mm"][1]),
        mosaic["mm_per_px"],
        mosaic["frames_registered"],
        bead["stations_with_bead"],
        bead["stations"],
        f(&bead["length_mm"]),
    ));
    if let Ok(img) = image::open(map.join("map.png")) {
        let mut img = img.to_rgb8();
        if img.width() > 1200 {
            let h = (f64::from(img.height()) * 1200.0 / f64::from(img.width())).round().max(1.0) as u32;
            img = image::imageops::resize(&img, 1200, h, image::imageops::FilterType::Triangle);
        }
        page.figure(
            "the bead map",
            &png_data_uri(&img)?,
            "The map: frames (dashed blue) and the camera path (blue), the measured centreline (green), flags (boxes, numbered as below).",
        );
    }
    if let Ok(svg) = std::fs::read_to_string(map.join("profile.svg")) {
        page.svg(&svg);
    }
    let rows: Vec<Vec<String>> = bead["flags"]
        .as_array()
        .map(|a| {
            a.iter()
                .enumerate()
                .map(|(i, fl)| {
                    vec![
                        (i + 1).to_string(),
                        format!("l:{}", fl["kind"].as_str().unwrap_or("?")),
                        format!("{}..{}", f(&fl["from_s_mm"]), f(&fl["to_s_mm"])),
                        format!("({}, {})", f(&fl["from_mm"][0]), f(&fl["from_mm"][1])),
                        format!("l:{}", fl["reason"].as_str().unwrap_or("")),
                        format!("l:{}", compact(&fl["frames"])),
                    ]
                })
                .collect()
        })
        .unwrap_or_default();
    if rows.is_empty() {
        page.p("No flags: no gap, the width inside its band, the contrast steady.");
    } else {
        page.table("flags", &["flag", "l:kind", "along (mm)", "at (mm)", "l:why", "l:frames"], &rows);
    }
    let t = &bead["truth"];
    if !t.is_null() {
        let g = |v: &Value| v.as_f64().map_or("-".to_string(), |x| format!("{x:.3}"));
        page.p(&format!(
            "Against the {}: centreline {} mm RMS, width {} mm RMS; frames placed {} mm RMS from their true poses.",
            t["source"].as_str().unwrap_or("truth"),
            g(&t["centreline_rms_mm"]),
            g(&t["width_rms_mm"]),
            g(&t["registration"]["placed_rms_mm"]),
        ));
    }
    Ok(())
}

/// A stop reason in words (`StopReason`'s Display), or its name and JSON.
fn stop_text(stop: &Value, name: Option<&str>) -> String {
    match (serde_json::from_value::<beadtrack_track::StopReason>(stop.clone()), name) {
        (Ok(s), _) => s.to_string(),
        (Err(_), Some(n)) => format!("{n} ({})", compact(stop)),
        (Err(_), None) => compact(stop),
    }
}

/// A JSON value as one short line.
fn compact(v: &Value) -> String {
    let s = match v {
        Value::String(s) => s.clone(),
        v => v.to_string(),
    };
    if s.chars().count() > 300 { format!("{}…", s.chars().take(300).collect::<String>()) } else { s }
}

fn eval_report(dir: &Path) -> Result<String> {
    let path = dir.join("eval.json");
    let eval: Value = serde_json::from_str(
        &std::fs::read_to_string(&path).with_context(|| format!("cannot read {}", path.display()))?,
    )
    .with_context(|| format!("{} is not JSON", path.display()))?;
    let rows = eval["rows"].as_array().with_context(|| format!("{}: no \"rows\"", path.display()))?;
    let runs = eval["runs"].as_array().cloned().unwrap_or_default();
    let mut page = Page::new(
        "beadtrack evaluation",
        &format!(
            "{} seeds per scenario; eval directory {}; beadtrack {}",
            eval["seeds"],
            dir.display(),
            env!("CARGO_PKG_VERSION")
        ),
    );
    page.h2("summary", "Summary (thesis chapter 5)");
    page.p("Mean over seeds; offsets in mm, first image excluded as in the thesis. The thesis column is its mean offset for the matching plate (sections 5.1 to 5.3).");
    let table: Vec<Vec<String>> = rows
        .iter()
        .map(|r| {
            let f = |k: &str| r[k].as_f64();
            vec![
                format!("l:{}", r["scenario"].as_str().unwrap_or("")),
                format!("l:{}", r["tracker"].as_str().unwrap_or("")),
                r["runs"].to_string(),
                f("images").map_or("–".into(), |v| format!("{v:.1}")),
                mm(f("mean_offset_mm")),
                mm(f("max_offset_mm")),
                pct(f("frac_below_1mm")),
                pct(f("frac_below_2mm")),
                pct(f("frac_below_5mm")),
                mm(f("end_error_mm")),
                mm(f("thesis_mean_offset_mm")),
                format!("l:{}", r["stops"].as_str().unwrap_or("")),
            ]
        })
        .collect();
    page.table(
        "summary",
        &[
            "l:scenario",
            "l:tracker",
            "runs",
            "images",
            "mean",
            "max",
            "< 1 mm",
            "< 2 mm",
            "< 5 mm",
            "end mm",
            "thesis mean",
            "l:stops",
        ],
        &table,
    );
    let mut names: Vec<String> = rows.iter().filter_map(|r| r["scenario"].as_str().map(String::from)).collect();
    names.dedup();

    page.h2("offsets", "Offset per image and track, seed 0");
    for name in &names {
        let seed0: Vec<&Value> = runs.iter().filter(|r| r["scenario"] == name.as_str() && r["seed"] == 0).collect();
        let labels: Vec<String> = seed0.iter().map(|r| r["tracker"].as_str().unwrap_or("?").to_string()).collect();
        let offs: Vec<Vec<f64>> = seed0
            .iter()
            .map(|r| {
                r["offsets_mm"]
                    .as_array()
                    .map(|a| a.iter().map(|v| v.as_f64().unwrap_or(f64::NAN)).collect())
                    .unwrap_or_default()
            })
            .collect();
        let series: Vec<(&str, &[f64])> = labels.iter().zip(&offs).map(|(l, o)| (l.as_str(), &o[..])).collect();
        let _ = writeln!(page.s, "<h3>{}</h3>", esc(name));
        page.svg(&plot::offsets_svg(&format!("{name}: offset per image"), &series, &[1.0, 2.0, 5.0])?);
        let tracks: Vec<(&str, Vec<[f64; 2]>)> = labels
            .iter()
            .zip(&seed0)
            .map(|(l, r)| {
                let c = r["centres_mm"]
                    .as_array()
                    .map(|a| a.iter().filter_map(|p| Some([p[0].as_f64()?, p[1].as_f64()?])).collect())
                    .unwrap_or_default();
                (l.as_str(), c)
            })
            .collect();
        let axes =
            beadtrack_sim::library::get(name).map(|sc| Simulator::new(sc).bead_axes_mm(0.25)).unwrap_or_default();
        if tracks.iter().any(|t| !t.1.is_empty()) {
            page.svg(&plot::track_svg(
                &format!("{name}: camera centres (workobject mm)"),
                &TrackPlot { axes: &axes, runs: &tracks, targets: &[] },
            )?);
        }
    }

    // One annotated start frame per scenario, and the detector's timings on it.
    page.h2("frames", "Start frames");
    page.p("The first frame of seed 0 of each scenario, detected with the eval's config (beadtrack tracker's detection settings), with the true bead axis dashed green.");
    let cfg = JobConfig::load(dir.join("config.toml").is_file().then(|| dir.join("config.toml")).as_deref())?;
    let mut detector = Detector::new(TrackerArg::Beadtrack.detect_config(&cfg))?;
    let mut samples = Vec::new();
    page.s.push_str("<div class=\"strip\">\n");
    for name in &names {
        let Ok(sc) = beadtrack_sim::library::get(name) else { continue };
        let mut sim = Simulator::new(sc);
        let pose = sim.start_pose(0);
        let frame = AnyFrame::U16(sim.render(pose, 0, 0));
        let det = detector.detect_with_stages(&frame)?;
        let roi = (det.roi.x as f64, det.roi.y as f64);
        let axes = sim.bead_axes_mm(0.25);
        let truth_axis = axes_in_frame(&sim, &axes, pose, frame.width(), frame.height(), roi);
        let caption = vec![name.clone(), format!("offset {:.2} mm", sim.truth(pose).offset_mm)];
        let ann = overlay::Annotations {
            mm_per_px: Some(sim.scenario().camera.mm_per_px),
            truth_axis: &truth_axis,
            caption: &caption,
            ..Default::default()
        };
        let img = overlay::of_detector(&detector, &frame, &det, &ann);
        page.figure(&format!("start frame of {name}"), &png_data_uri(&img)?, name);
        detector.set_timing(true);
        for _ in 0..5 {
            if detector.detect(&frame).is_ok() {
                samples.push(detector.stage_times().named());
            }
        }
        detector.set_timing(false);
    }
    page.s.push_str("</div>\n");
    timing_section(&mut page, &median_times(&samples), &format!("{} detections of the start frames", samples.len()))?;

    page.h2("notes", "Notes: runs that did not end at the bead's end");
    let odd: Vec<Vec<String>> = runs
        .iter()
        .filter(|r| r["stop_reason"] != "bead_end")
        .map(|r| {
            vec![
                format!("l:{}", r["scenario"].as_str().unwrap_or("")),
                format!("l:{}", r["tracker"].as_str().unwrap_or("")),
                r["seed"].to_string(),
                format!("l:{}", stop_text(&r["stop"], r["stop_reason"].as_str())),
            ]
        })
        .collect();
    if odd.is_empty() {
        page.p("Every run stopped at the bead's end.");
    } else {
        page.p(&format!("{} of {} runs.", odd.len(), runs.len()));
        page.table("notes", &["l:scenario", "l:tracker", "seed", "l:stop"], &odd);
    }

    page.h2("config", "Config used");
    match std::fs::read_to_string(dir.join("config.toml")) {
        Ok(t) => page.pre(&t),
        Err(_) => page.p(
            "This eval directory has no config.toml (an older beadtrack); the shipped configs/track.toml is assumed.",
        ),
    }
    Ok(page.finish())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn escaping_covers_markup() {
        assert_eq!(esc("<a href=\"x\">&'</a>"), "&lt;a href=&quot;x&quot;&gt;&amp;&#39;&lt;/a&gt;");
    }

    #[test]
    fn the_strip_keeps_first_last_and_notable_frames_within_the_count() {
        let step: Step = serde_json::from_value(serde_json::json!({
            "index": 0, "pose": {"x_mm": 0.0, "y_mm": 0.0, "theta_deg": 0.0}, "width": 4, "height": 4,
            "detection": serde_json::to_value(beadtrack_core::BeadDetection::not_found(
                beadtrack_core::DetectionMode::General,
                beadtrack_core::Roi { x: 0, y: 0, width: 4, height: 4 },
                beadtrack_core::NoBeadReason::ConstantFrame)).unwrap(),
            "decision": {"action": "move", "command": {"dx_mm": 0.0, "dy_mm": 0.0, "dtheta_deg": 0.0},
                "stop": null, "rect_px": null, "target_px": null, "offset_px": null, "increment_mm": 0.0,
                "first_image": false, "red_zone_px": [], "swapped": false, "travelled_mm": 0.0},
        }))
        .unwrap();
        let mut steps: Vec<Logged> =
            (0..40).map(|_| Logged { step: step.clone(), truth: Value::Null, events: Vec::new() }).collect();
        for l in steps.iter_mut() {
            l.step.decision.action = beadtrack_track::Action::Move;
        }
        steps[17].step.decision.action = beadtrack_track::Action::Hold;
        let pick = pick_frames(&steps, 8);
        assert_eq!(pick.len(), 8, "{pick:?}");
        assert_eq!(pick[0], 0);
        assert_eq!(*pick.last().unwrap(), 39);
        assert!(pick.contains(&17), "{pick:?}");
        assert!(pick.windows(2).all(|w| w[0] < w[1]));
        assert_eq!(pick_frames(&steps[..3], 8), vec![0, 1, 2]);
        assert_eq!(pick_frames(&steps[..1], 8), vec![0]);
    }
}
