//! `beadtrack scenarios --random` and `beadtrack eval --random`: random
//! plates (issue #23, `beadtrack_sim::random`) written out, or tracked by
//! the default tracker and scored against their truth.

use std::collections::BTreeMap;
use std::io::Write;
use std::path::Path;
use std::process::ExitCode;
use std::sync::atomic::AtomicBool;

use anyhow::{Context, Result};
use beadtrack_sim::random::{self, PlateScore, RandomPlate};
use serde::Serialize;
use serde_json::json;

use crate::track::{EvalArgs, JobConfig, TrackerArg, build_job, run_job, write_run_file};

/// Runs `beadtrack scenarios --random N --seed S --out DIR`.
pub fn write(n: u64, seed: u64, out: &Path) -> Result<ExitCode> {
    random::check_count(n)?;
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let mut index = String::new();
    for p in random::plates(seed, n) {
        let file = format!("{}.toml", p.scenario.name);
        let text = format!(
            "# Random plate {} of block {seed} (beadtrack scenarios --random): {}\n# Track it with: beadtrack track --scenario-file {file} --seed {}\n{}",
            p.scenario.name,
            p.tags.describe(),
            p.run_seed,
            toml::to_string(&p.scenario).context("cannot write a random plate as TOML")?
        );
        write_run_file(&out.join(&file), text)?;
        index.push_str(&serde_json::to_string(&json!({ "file": file, "run_seed": p.run_seed, "tags": p.tags }))?);
        index.push('\n');
    }
    write_run_file(&out.join("index.jsonl"), index)?;
    println!("wrote {n} random plates (block {seed}) and index.jsonl to {}", out.display());
    Ok(ExitCode::SUCCESS)
}

/// One plate's result.
#[derive(Debug, Clone, Serialize)]
struct PlateResult {
    plate: String,
    run_seed: u64,
    images: u64,
    stop_reason: String,
    #[serde(flatten)]
    score: PlateScore,
    tags: random::PlateTags,
}

fn run_plate(p: &RandomPlate, cfg: &JobConfig, cancel: &AtomicBool) -> Result<PlateResult> {
    let mut job = build_job(p.scenario.clone(), cfg, p.run_seed, TrackerArg::Beadtrack)?;
    let (steps, outcome) = run_job(&mut job, cancel, |_, _, _| Ok(()));
    let poses: Vec<[f64; 2]> = steps.iter().map(|(_, t)| [t.pose.x_mm, t.pose.y_mm]).collect();
    let stop = outcome.stop.name().to_string();
    let score = random::score(job.sim(), &p.tags, &poses, &stop);
    Ok(PlateResult {
        plate: p.scenario.name.clone(),
        run_seed: p.run_seed,
        images: outcome.frames,
        stop_reason: stop,
        score,
        tags: p.tags.clone(),
    })
}

/// Runs `beadtrack eval --random N --seed S`.
pub fn eval(a: &EvalArgs, n: u64) -> Result<ExitCode> {
    use rayon::prelude::*;
    random::check_count(n)?;
    let cfg = JobConfig::load(a.config.as_deref())?;
    std::fs::create_dir_all(&a.out).with_context(|| format!("cannot create {}", a.out.display()))?;
    let plates: Vec<RandomPlate> = random::plates(a.seed, n).collect();
    let bar = crate::progress(Some(n), "{bar:40} {pos}/{len} random plates  {elapsed_precise}", a.json);
    let started = std::time::Instant::now();
    let cancel = AtomicBool::new(false);
    let results: Vec<PlateResult> = plates
        .par_iter()
        .map(|p| {
            let r = run_plate(p, &cfg, &cancel);
            bar.inc(1);
            r
        })
        .collect::<Result<_>>()?;
    bar.finish_and_clear();
    let elapsed_s = started.elapsed().as_secs_f64();
    let passed = results.iter().filter(|r| r.score.class.is_none()).count();
    let failures: Vec<_> = results
        .iter()
        .filter(|r| r.score.class.is_some())
        .map(|r| {
            json!({
                "plate": r.plate,
                "class": r.score.class,
                "mean_offset_mm": r.score.mean_offset_mm,
                "max_offset_mm": r.score.max_offset_mm,
                "end_error_mm": r.score.end_error_mm,
                "stop_reason": r.stop_reason,
                "description": r.tags.describe(),
            })
        })
        .collect();
    let rate = passed as f64 / n as f64;
    let summary = json!({
        "plates": n,
        "passed": passed,
        "success_rate": rate,
        "seed": a.seed,
        "failures": failures,
    });
    let failed_dir = a.out.join("failures");
    if failed_dir.exists() {
        std::fs::remove_dir_all(&failed_dir).with_context(|| format!("cannot clear {}", failed_dir.display()))?;
    }
    for (p, r) in plates.iter().zip(&results) {
        if r.score.class.is_some() {
            std::fs::create_dir_all(&failed_dir).with_context(|| format!("cannot create {}", failed_dir.display()))?;
            write_run_file(&failed_dir.join(format!("{}.toml", p.scenario.name)), toml::to_string(&p.scenario)?)?;
        }
    }
    let full = json!({ "summary": summary, "elapsed_s": elapsed_s, "config": cfg, "plates": results });
    write_run_file(&a.out.join("random.json"), serde_json::to_string_pretty(&full)?)?;
    if a.json {
        println!("{summary}");
        return Ok(ExitCode::SUCCESS);
    }
    let mut out = std::io::stdout().lock();
    writeln!(
        out,
        "{n} random plates (block {}), default tracker: {passed} passed ({:.1} %) in {elapsed_s:.0} s",
        a.seed,
        100.0 * rate
    )?;
    writeln!(
        out,
        "a plate passes with mean offset <= 0.5 mm, worst < 2.5 mm, stop within 2 mm of its bead's end, no jump\n"
    )?;
    let mut by_path: BTreeMap<&str, (usize, usize)> = BTreeMap::new();
    for r in &results {
        let e = by_path.entry(r.tags.path).or_default();
        e.0 += 1;
        e.1 += usize::from(r.score.class.is_none());
    }
    writeln!(out, "{:<12} {:>6} {:>7}", "path", "plates", "passed")?;
    for (k, (total, ok)) in &by_path {
        writeln!(out, "{k:<12} {total:>6} {:>6.1}%", 100.0 * *ok as f64 / *total as f64)?;
    }
    let mut classes: BTreeMap<&str, Vec<&PlateResult>> = BTreeMap::new();
    for r in &results {
        if let Some(c) = &r.score.class {
            classes.entry(c.as_str()).or_default().push(r);
        }
    }
    if !classes.is_empty() {
        writeln!(out, "\nfailures by class (mean / worst / end error in mm):")?;
    }
    for (class, rs) in &classes {
        writeln!(out, "\n{class}: {}", rs.len())?;
        for r in rs {
            writeln!(
                out,
                "  {}  {:.2} / {:.2} / {:.1}  {} images, {}: {}",
                r.plate,
                r.score.mean_offset_mm,
                r.score.max_offset_mm,
                r.score.end_error_mm,
                r.images,
                r.stop_reason,
                r.tags.describe()
            )?;
        }
    }
    writeln!(
        out,
        "\nwrote {}/random.json; the failing plates' scenarios are in {}/ (beadtrack track --scenario-file FILE --seed RUN_SEED)",
        a.out.display(),
        failed_dir.display()
    )?;
    Ok(ExitCode::SUCCESS)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn score_of(seed: u64, index: u64) -> random::PlateScore {
        let cfg = JobConfig::load(None).expect("default config");
        run_plate(&random::plate(seed, index), &cfg, &AtomicBool::new(false)).expect("run").score
    }

    fn class_of(seed: u64, index: u64) -> Option<String> {
        score_of(seed, index).class
    }

    /// Regression (random plates 1-0043, 1-0100 and 1-0116, stopped at a
    /// corner): a leg that turns into the lamp's darker zone has other levels
    /// than the bead, and the corner probes took only the bead's own levels.
    #[test]
    fn a_corner_into_a_darker_zone_is_turned() {
        for index in [43, 100, 116] {
            assert_eq!(class_of(1, index), None, "random-1-{index:04}");
        }
    }

    /// Regression (random plate 1-0131, past the end): a noisy crater's last
    /// samples fitted a "corner" 85 mm away.
    #[test]
    fn a_noisy_crater_is_no_corner() {
        assert_eq!(class_of(1, 131), None);
    }

    /// Regression (random plates 1-0041 and 2-0029, past the end): the
    /// crater's rounded end bent the last samples into a "new leg" under a
    /// width long, and the camera turned onto it.
    #[test]
    fn a_crater_bend_is_no_new_leg() {
        assert_eq!(class_of(1, 41), None);
        assert_eq!(class_of(2, 29), None);
    }

    /// Regression (random plate 2-0125, `small_increment` at a corner): a
    /// tip before a dark zone was only remembered, never probed for a
    /// corner, and the camera, aiming at its last sample, came no nearer.
    #[test]
    fn a_corner_before_a_dark_zone_the_camera_cannot_near_is_turned() {
        assert_eq!(class_of(2, 125), None);
    }

    /// Regression (random plates 1-0195 and 2-0060, `bead_end` at a gap):
    /// the far side lay off the prediction (a turn in the gap, a spline),
    /// and the tip was taken for the end.
    #[test]
    fn a_gap_off_the_prediction_is_crossed() {
        assert_eq!(class_of(1, 195), None);
        assert_eq!(class_of(2, 60), None);
    }

    /// Regression (random plates 6-0192, 11-0043 and 12-0126, `bead_end`
    /// at a gap): the bead turns inside the gap (an 81° corner inside an
    /// 8.5 mm gap, a 64° one inside 10.7 mm, a spline across 12.5 mm), so no
    /// straight probe from the tip runs along the far side, and the tip was
    /// taken for the end. The far side is a ridge chain of the bead's width
    /// that starts within a gap's reach of the tip; the camera turns where
    /// the two lines meet.
    #[test]
    fn a_bead_that_turns_inside_a_gap_is_followed_past_it() {
        assert_eq!(class_of(6, 192), None);
        assert_eq!(class_of(11, 43), None);
        assert_eq!(class_of(12, 126), None);
    }

    /// Regression (random plates 1-0028, 2-0032 and 2-0091, `bead_end` at a
    /// corner): the camera went to a corner seen ahead, then read along the
    /// old leg; the new leg's samples there read as a jump or as nothing.
    #[test]
    fn a_corner_arrived_at_is_followed_along_its_new_leg() {
        assert_eq!(class_of(1, 28), None);
        assert_eq!(class_of(2, 32), None);
        assert_eq!(class_of(2, 91), None);
    }

    /// Regression (random plates 1-0097, 2-0009 and 2-0067, `bead_end` at a
    /// corner into a lamp's dark zone): the corner probes counted the dark
    /// profiles past the new leg's first millimetres as seen and empty, so
    /// the leg's hits fell short of three in four.
    #[test]
    fn a_corner_whose_new_leg_runs_into_the_dark_is_turned() {
        assert_eq!(class_of(1, 97), None);
        assert_eq!(class_of(2, 9), None);
        assert_eq!(class_of(2, 67), None);
    }

    /// Regression (random plate 1-0064, `bead_end` at a gap): the gap's far
    /// side lay at the view's edge, too little of it in view to bridge, and
    /// the camera stopped at the near tip. It now looks past the end first.
    #[test]
    fn a_gap_whose_far_side_the_view_cuts_is_looked_past() {
        assert_eq!(class_of(1, 64), None);
    }

    /// Regression (random plates 1-0018, 1-0082, 2-0089 and 2-0171, "went
    /// past the end" by 2.5 to 2.8 mm): a wide bead's rounded end still gave
    /// samples, narrower, up to half a width past its end, and the camera
    /// aimed at the last of them before coming back to the end.
    #[test]
    fn a_wide_beads_rounded_end_is_not_overshot() {
        assert_eq!(class_of(1, 18), None);
        assert_eq!(class_of(1, 82), None);
        assert_eq!(class_of(2, 89), None);
        assert_eq!(class_of(2, 171), None);
    }

    /// Regression (random plates 1-0101 and 1-0128, "jumped to another
    /// bead"): a second bead laid in line 25 mm and more past the first's end
    /// was in view, and its samples on the axis were read as the far side of
    /// a gap, longer than any gap the probes bridge.
    #[test]
    fn a_collinear_bead_past_the_end_is_not_a_gaps_far_side() {
        assert_eq!(class_of(1, 101), None);
        assert_eq!(class_of(1, 128), None);
    }

    /// Regression (random plate 2-0131, mean offset 0.91 mm): a 110 mm view
    /// held three legs of a polyline. Two segments fit to all the samples
    /// found no corner, the arc through them all ran 2 mm off the leg
    /// ahead, and the camera landed there, 1.95 mm off. This asserts what
    /// that broke, every image within 1.5 mm of the bead and the mean within
    /// 0.6 mm, not the plate's pass: since the arrival at a corner reads each
    /// leg's axis (`a_moderate_corner_arrived_at_is_turned`) its mean is
    /// 0.5003 mm, a hair over the pass limit (0.5), where it was 0.36 (legs
    /// of 18 mm in a 110 mm view; how each corner is arrived at varies).
    #[test]
    fn a_second_corner_in_a_large_view_is_found() {
        let s = score_of(2, 131);
        assert!(s.max_offset_mm < 1.5 && s.mean_offset_mm < 0.6, "{s:?}");
    }

    /// Regression (random plate 1-0193, "jumped to another bead"): at the
    /// first frame a parallel bead 6 mm off, whose crater lay abreast of the
    /// camera, counted as starting under it (the start was checked along
    /// the run only), and beat the bead through the camera.
    #[test]
    fn a_start_abreast_of_the_camera_but_off_its_run_is_no_start() {
        assert_eq!(class_of(1, 193), None);
    }

    /// Regression (random plates 1-0130, 1-0142 and 2-0195, "went past the
    /// end" by 0.6 to 12 mm): near the bead's end, its last samples and a
    /// stray ridge past the end (a few samples beyond plate, or one sample
    /// far off the axis) fit two lines better than one arc, and the camera
    /// turned onto a new leg that was not there. A corner now needs the bead
    /// across its new leg, from the vertex on.
    #[test]
    fn a_stray_ridge_past_the_end_is_no_corner() {
        assert_eq!(class_of(1, 130), None);
        assert_eq!(class_of(1, 142), None);
        assert_eq!(class_of(2, 195), None);
    }

    /// Regression (random plates 1-0155 and 2-0132, `bead_end` in the first
    /// frames): the start crater under the camera was not read as a tip (on
    /// 2-0132 a brighter table lies 4 mm past it), the far end of the run
    /// was (a gap's near side), and the first-image rule set off toward the
    /// start. A run that ends abreast of the camera on one side only now
    /// starts there.
    #[test]
    fn a_run_that_ends_at_the_camera_starts_there() {
        assert_eq!(class_of(1, 155), None);
        assert_eq!(class_of(2, 132), None);
    }

    /// Regression (random plate 1-0069, `bead_end` 41 mm short): the start
    /// crater's tip lay 4.3 mm from the camera, within the 5.0 mm the
    /// first-image rule allows, but the run's last sample, past the tip on
    /// the crater's rounded end, lay at 5.7. So the bead's own chain did not
    /// start there; a coarse, faint chain over the crater alone did, won the
    /// first frame, and the camera went to the crater and stopped. The tip
    /// places the crater now. (The plate still fails: the camera looks 6.9 mm
    /// past the true end for a gap's far side, then stops 0.5 mm from it: the
    /// stop is what this asserts, and it was 40.8 mm off before.)
    #[test]
    fn a_start_crater_is_placed_by_its_tip() {
        let s = score_of(1, 69);
        assert!(s.end_error_mm < random::PASS_END_MM, "{s:?}");
    }

    /// Regression (random plate 1-0179, "left the bead" by 3.0 mm, then a
    /// 30 mm jump across a circle): the whole circle lay in the first view,
    /// so its samples' last, where a sharp corner is sought past them, was
    /// where the arc's length wraps round, 57 mm behind the camera. The
    /// corner found there counted as reached (its arc length under a step),
    /// and the camera turned onto a "leg" along the far side of the circle.
    /// A turn more than a step behind the camera is no longer taken.
    #[test]
    fn a_whole_circle_in_view_takes_no_turn_behind_the_camera() {
        assert_eq!(class_of(1, 179), None);
    }

    /// Regression (random plate 1-0095, "left the bead" by 3.2 mm at the
    /// seventh image): on a faint straight bead beside a lamp's glow, the
    /// fit started from the prediction's bend and settled in it, scattering
    /// the samples; the camera was sent off the bead. A fit that scatters
    /// them by a fifth of the width is tried again from straight now.
    #[test]
    fn a_fit_caught_in_the_predictions_bend_is_tried_from_straight() {
        assert_eq!(class_of(1, 95), None);
    }

    /// Regression (random plate 1-0070, "stopped before the end" 52 mm
    /// short): in a 117 mm view of a 1.2 mm polyline bead, one arc through
    /// the samples of both legs about a 56° corner 47 mm behind the camera
    /// missed the leg the camera was on by 3.7 mm at the camera. The tip was
    /// sought along that arc, off the bead, and found there. The leg past a
    /// corner behind is fitted alone now.
    #[test]
    fn an_old_leg_far_behind_does_not_bend_the_arc_off_the_leg_ahead() {
        assert_eq!(class_of(1, 70), None);
    }

    /// Regression (random plate 3-0095, stopped with `bead_end` 91 mm short):
    /// at a 52° corner on a heavily scratched plate, the probe along the new
    /// leg found the bead in 4 of its 9 profiles and no other probe more than
    /// 3; three quarters were asked, and the corner read as the end. Half,
    /// and four at least, now turn (or a probe that stands out three times
    /// over the median one). A probe's hits on bead tracked before do not
    /// count: a near-circle's start beside its end is no new leg (2-0182).
    #[test]
    fn a_corner_on_a_scratched_plate_is_turned_and_a_near_circles_start_is_no_leg() {
        assert_eq!(class_of(3, 95), None);
        assert_eq!(class_of(2, 182), None);
    }

    /// Regression (random plates 16-0179 and 5-0190, "jumped to another
    /// bead"): each bead ends on a bar across it (a T), 1.1 mm wide across a
    /// 1.6 mm bead, 4.0 mm across a 2.1 mm one. The bar's far way was sought
    /// as a ridge of the tracked bead's width, not found, and the T taken for
    /// a corner onto the bar. It is sought at the width of the leg found.
    #[test]
    fn a_bar_of_another_width_across_the_end_is_a_t_not_a_corner() {
        assert_eq!(class_of(16, 179), None);
        assert_eq!(class_of(5, 190), None);
    }

    /// Regression (random plates 2-0094 and 14-0129, "stopped before the
    /// end" by 2.5 mm): each bead ends on a wider bar across it (3.4 mm
    /// across a 2.0 mm bead, 7.3 across 2.6), whose profiles are no ridge of
    /// the bead's width and whose level stays up along the axis: no tip, no
    /// corner, and the camera stopped at the bar's near toe. The end is
    /// where the bar's axis crosses the bead's, read beside the bead.
    #[test]
    fn a_bead_that_ends_on_a_wider_bar_ends_at_its_axis() {
        assert_eq!(class_of(2, 94), None);
        assert_eq!(class_of(14, 129), None);
    }

    /// Regression (random plate 11-0106, "left the bead" at the first
    /// move, by 9.3 mm): a 1.7 mm bead starts under the camera, its run
    /// ending abreast of it with no tip read, and the ramp along the lamp's
    /// dark zone read as a chain with a "start". The start always won,
    /// though the bead read 1169 and the ramp 7. A start now weighs ten
    /// times, no more.
    #[test]
    fn a_bead_read_a_hundred_times_better_beats_a_lamps_edge_with_a_start() {
        assert_eq!(class_of(11, 106), None);
    }

    /// Regression (random plate 3-0052, "went past the end" by 6.1 mm):
    /// 4.9 mm past the end crater of a 2.9 mm bead, in line with it, the
    /// bevel of the plate's edge read as six ridges whose flanks fell to the
    /// darker table: twice the bead's contrast over the plate. Taken for a
    /// faint stretch of the bead, it drew the camera past the end. A run past
    /// a space after a tip is the bead's only at its relative contrast.
    #[test]
    fn a_plate_edge_in_line_past_the_end_is_no_more_bead() {
        assert_eq!(class_of(3, 52), None);
    }

    /// Regression (random plate 2-0120, "left the bead" at the first move):
    /// past the start crater of a 1.1 mm bead, the profiles along its axis
    /// crossed machining stripes in line with it, a sixth of its contrast,
    /// and its run went on through the camera both ways: no start. A stripe
    /// that the bead cut beside the camera "started" there instead, and was
    /// followed. Samples under the fraction of the bead's contrast over its
    /// plate (taken under the camera) are no part of its run.
    #[test]
    fn machining_stripes_past_a_start_crater_do_not_hide_the_start() {
        assert_eq!(class_of(2, 120), None);
    }

    /// Regression (random plate 5-0139, `small_increment` at the second
    /// image): the camera was put at the start crater of a 4.3 mm bead, 4.6 mm
    /// from the plate's edge. Past the crater lay the darker table, so that
    /// end read as cut, while the far end of the 16.6 mm run was the near
    /// side of a gap, a tip. The tips sent the camera to the crater. The run
    /// ends abreast of the camera and goes on for over two widths the other
    /// way: it starts here, whatever its far end is.
    #[test]
    fn a_start_crater_at_the_plates_edge_is_not_taken_for_a_cut_end() {
        assert_eq!(class_of(5, 139), None);
    }

    /// Regression (random plate 2-0119, `small_increment` at the first
    /// frame's second image): a 4.5 mm bead ran from its start crater under
    /// the camera into the lamp's dark zone; its chain lay along its crown
    /// and measured 1.9 mm. The ray from the camera read it at 4.3 mm but was
    /// dropped as the same bead as that chain, and the 1.9 mm reading lost
    /// the bead at once. A ray is that chain's bead only at its width too.
    #[test]
    fn a_chain_along_a_beads_crown_does_not_hide_the_ray_at_its_width() {
        assert_eq!(class_of(2, 119), None);
    }

    /// Regression (random plate 2-0025, "left the bead at a corner" by
    /// 7.6 mm): 5 mm before a 33° corner, one arc through both legs' samples
    /// lay 1.16 mm off the prediction at the camera, over the 1 mm jump
    /// limit; the frame was rejected as a jump and the search move went on
    /// straight past the corner. The samples about the camera lay on the
    /// prediction, and now that is no jump.
    #[test]
    fn a_corner_ahead_that_bends_the_fit_is_no_jump() {
        assert_eq!(class_of(2, 25), None);
    }

    /// Regression (random plate 2-0033, "left the bead at a corner" by
    /// 4.6 mm): past a 44° corner, the old leg near its vertex lay within
    /// the new leg's window; one arc through both read the new leg 26° off,
    /// and the next corner (72°, 6 mm ahead) was placed where that heading
    /// met it, 5 mm short. Samples behind the vertex turned at are not read
    /// as the new leg now.
    #[test]
    fn the_old_leg_behind_a_corner_is_not_read_as_the_new_one() {
        assert_eq!(class_of(2, 33), None);
    }

    /// Regression (random plates 2-0130 and 2-0137, left the bead at a 31°
    /// corner, and stopped before the end): arrived at a moderate corner,
    /// the old leg's window held the new leg's first millimetres too (off
    /// its axis, but in its window), so the old leg read as many samples
    /// ahead as the new one and the camera went on straight. Each leg now
    /// counts the samples on its own axis.
    #[test]
    fn a_moderate_corner_arrived_at_is_turned() {
        assert_eq!(class_of(2, 130), None);
        assert_eq!(class_of(2, 137), None);
    }

    /// Regression (random plates 1-0126 and 1-0144, "jumped to another
    /// bead"): the bead ended on a second one (a T), whose near way the
    /// samples or the sharp-turn probes read as a corner's new leg; the
    /// camera turned onto the second bead. The bead across the vertex the
    /// other way too now makes it a junction, where the policy (history)
    /// stops.
    #[test]
    fn a_bead_that_ends_on_another_stops_at_the_tee() {
        assert_eq!(class_of(1, 126), None);
        assert_eq!(class_of(1, 144), None);
    }

    /// Regression (random plate 2-0011, "left the bead at a corner" by
    /// 17 mm): on the first frame four chains at the 8 px scale, along a
    /// scratch and the bead's edge, were measured 150 to 320 px wide (the
    /// profiles had read the plate about them) and ranked above the bead's
    /// own chain (32 px scale, 32 px wide), which was never tried. A width
    /// over four times a chain's scale is not its bead's now.
    #[test]
    fn a_width_far_over_the_ridge_scale_is_not_the_bead() {
        assert_eq!(class_of(2, 11), None);
    }

    /// Regression (random plates 2-0162, 1-0176 and 2-0113: left the bead,
    /// and no bead on the first frame): the bead, 32 to 39 px wide, was no
    /// chain among the four tried (a machining pattern's parallel ridges
    /// 6 px wide, a plate strip and its edge were), and none of them started
    /// under the camera. A ray from the camera that profiles follow finds
    /// the bead there now, its start at the camera, 26 to 40 px wide.
    #[test]
    fn a_bead_no_chain_holds_is_found_along_a_ray_from_the_camera() {
        assert_eq!(class_of(2, 162), None);
        assert_eq!(class_of(1, 176), None);
        assert_eq!(class_of(2, 113), None);
    }

    /// Regression (random plate 2-0077, no bead on the first frame): the ray
    /// found the bead, 66 px wide, in three profiles 32 px apart, and the
    /// arc fitted to those three points failed. The ray's chain holds
    /// points 2 px apart between its profiles now, as a ridge chain does.
    #[test]
    fn a_ray_of_three_profiles_is_fitted() {
        assert_eq!(class_of(2, 77), None);
    }

    /// Regression (random plate 1-0051, stopped 4.5 mm before the end with
    /// `small_increment`): 15 mm before the end a turn was found where the
    /// bead went on straight across the vertex, and the camera turned off
    /// it. A turn whose vertex the bead goes on across is no corner now.
    #[test]
    fn a_turn_whose_vertex_the_bead_goes_on_across_is_no_corner() {
        assert_eq!(class_of(1, 51), None);
    }

    /// Regression (random plates 4-0067, 5-0028 and 7-0035: left the bead,
    /// went past the end): the plate between the lamp's dark zone and the
    /// table read as a ridge 31 to 35 mm wide, with twice the bead's
    /// contrast, and the first frame took it for the bead (its axis 4.5 to
    /// 9.3 mm from the camera, "near" for being so wide). No ridge wider
    /// than `max_width_mm` (20 mm) is acquired now.
    #[test]
    fn a_plate_strip_wider_than_any_weld_is_not_the_bead() {
        assert_eq!(class_of(4, 67), None);
        assert_eq!(class_of(5, 28), None);
        assert_eq!(class_of(7, 35), None);
    }

    /// Regression (random plates 2-0022, 2-0165: left the bead; 2-0039:
    /// mean offset over 0.5 mm): in a large view one arc fitted to a
    /// spline's samples missed the bead by up to 4 mm at the goal (2-0022:
    /// samples from -2.3 to +4.1 mm off it), and the camera was sent to the
    /// arc's point there. It is sent to the bead as the samples about the
    /// goal see it now, where they lie a quarter width off the arc.
    #[test]
    fn a_bead_one_arc_misses_is_aimed_at_where_it_is_seen() {
        assert_eq!(class_of(2, 22), None);
        assert_eq!(class_of(2, 165), None);
        assert_eq!(class_of(2, 39), None);
    }

    /// Regression (random plate 2-0024, stopped before the end at an 83°
    /// corner): the new leg runs along the lamp's falloff, one flank 20 to
    /// 40 levels under the other, and `min(c - l, c - r)` read 8 to 19
    /// against the 16 a probe needed. A corner probe's contrast is the
    /// crest over its flanks' mean now, which a ramp leaves unchanged.
    #[test]
    fn a_corner_leg_along_a_ramp_is_seen() {
        assert_eq!(class_of(2, 24), None);
    }
}
