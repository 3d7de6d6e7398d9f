//! What each fuzz target does with its input, shared by the `cargo fuzz`
//! targets (`fuzz/fuzz_targets/*.rs`) and the stable replay of the committed
//! corpora (`crates/beadtrack-cli/tests/fuzz_corpora.rs`), so that `cargo
//! test` runs exactly what was fuzzed. A body may refuse its input; it must
//! not panic, hang or allocate unboundedly (issues #6 and #10).

#![allow(dead_code)] // each fuzz target uses one body
use beadtrack_core::{AnyFrame, Frame};
use beadtrack_robot::emulator::{ControllerProtocol, EgmController};
use beadtrack_robot::link::Protocol;

/// What a target does with one input.
pub type Body = fn(&[u8]);

/// The targets with a corpus in `fuzz/corpus/<name>`, and their bodies.
/// (`mat73` is left out: it needs `--features mat73`, and libhdf5 has a
/// heap overflow beadtrack cannot avoid; see fuzz/README.md.)
pub const TARGETS: [(&str, Body); 8] = [
    ("recording", recording),
    ("frame", frame),
    ("annotations", annotations),
    ("egm", egm),
    ("rsi", rsi),
    ("rapid", rapid),
    ("config", config),
    ("detect", detect),
];

fn temp_file(tag: &str, ext: &str, bytes: &[u8]) -> Option<std::path::PathBuf> {
    let path = std::env::temp_dir().join(format!(
        "beadtrack-fuzz-{tag}-{}-{:?}.{ext}",
        std::process::id(),
        std::thread::current().id()
    ));
    std::fs::write(&path, bytes).ok().map(|()| path)
}

/// Every recording reader: the first byte picks the extension (the readers
/// also sniff content), the rest is the file.
pub fn recording(data: &[u8]) {
    const EXTENSIONS: [&str; 5] = ["ptw", "sfmov", "mat", "tiff", "png"];
    let Some((&pick, bytes)) = data.split_first() else { return };
    let ext = EXTENSIONS[pick as usize % EXTENSIONS.len()];
    let Some(path) = temp_file("recording", ext, bytes) else { return };
    if let Ok(mut r) = beadtrack_io::open_recording(&path, &beadtrack_io::OpenOptions::default()) {
        for k in 0..r.len().min(8) {
            let _ = r.read(k);
        }
    }
    let _ = std::fs::remove_file(&path);
}

/// The PNG/TIFF frame reader.
pub fn frame(data: &[u8]) {
    let Some(path) = temp_file("frame", "img", data) else { return };
    let _ = beadtrack_io::read_frame(&path);
    let _ = std::fs::remove_file(&path);
}

/// The annotation CSV of `beadtrack measure`; the first byte's low bit picks
/// whether the file is in mm.
pub fn annotations(data: &[u8]) {
    if let Ok(text) = std::str::from_utf8(data) {
        let _ = beadtrack_track::measure::parse_annotations(text, data.first().is_some_and(|b| b & 1 == 1));
    }
}

/// EGM: the robot's `EgmRobot` as beadtrack decodes it, and beadtrack's
/// `EgmSensor`/`EgmSensorPathCorr` as the emulated controller decodes it.
pub fn egm(data: &[u8]) {
    use beadtrack_robot::egm::{Egm, EgmMode};
    let _ = Egm::new(EgmMode::PathCorrection).decode(data);
    let _ = Egm::new(EgmMode::PoseGuidance).decode(data);
    let _ = EgmController { path: true }.parse_reply(data);
    let _ = EgmController { path: false }.parse_reply(data);
}

/// RSI: the robot's XML as beadtrack decodes it, then beadtrack's reply as the
/// emulated controller decodes it.
pub fn rsi(data: &[u8]) {
    use beadtrack_robot::rsi::{Rsi, RsiConfig, RsiController};
    let mut link = Rsi::new(RsiConfig::default(), 0.5);
    let _ = link.decode(data);
    let _ = link.decode(data);
    let _ = RsiController::new(RsiConfig::default(), 4).parse_reply(data);
}

/// RAPID socket lines (`POSE <seq> <x> <y> <z> <rz>`), one per line.
pub fn rapid(data: &[u8]) {
    let text = String::from_utf8_lossy(data);
    for line in text.lines() {
        let _ = beadtrack_robot::rapid::parse_pose(line.trim_end());
    }
}

/// The TOML parsers: the first byte picks detect config, scenario,
/// calibration, robot link config, or tracker configs; each is parsed and
/// validated, and a valid detect config or scenario is used once.
pub fn config(data: &[u8]) {
    let Some((&pick, bytes)) = data.split_first() else { return };
    let Ok(text) = std::str::from_utf8(bytes) else { return };
    match pick % 5 {
        0 => {
            // A config that validates must run on a frame in bounded time and memory.
            if let Ok(cfg) = beadtrack_vision::DetectConfig::from_toml(text)
                && let Ok(mut det) = beadtrack_vision::Detector::new(cfg)
            {
                let band: Vec<u16> =
                    (0..64 * 48_i32).map(|i| if (i / 64 - i % 64 / 2 - 10).abs() < 4 { 9000 } else { 5000 }).collect();
                let _ = det.detect_with_stages(&AnyFrame::U16(Frame::from_vec(64, 48, band).expect("64 x 48")));
            }
        }
        1 => {
            // A scenario that validates must build and render in bounded time and memory.
            if let Ok(s) = beadtrack_sim::Scenario::from_toml(text, "fuzz")
                && s.validate().is_ok()
                && s.camera.width_px * s.camera.height_px <= 1 << 18
            {
                let mut sim = beadtrack_sim::Simulator::new(s);
                let start = sim.start_pose(0);
                let _ = sim.render(start, 0, 0);
            }
        }
        2 => {
            let _ = beadtrack_track::Calibration::from_toml(text);
        }
        3 => {
            if let Ok(c) = toml::from_str::<beadtrack_robot::LinkConfig>(text) {
                let _ = c.validate();
            }
        }
        _ => {
            if let Ok(c) = toml::from_str::<beadtrack_track::TrackerConfig>(text) {
                let _ = c.validate();
            }
            if let Ok(c) = toml::from_str::<beadtrack_track::BeadConfig>(text) {
                let _ = c.validate();
            }
        }
    }
}

/// The detector on an arbitrary frame: byte 0 picks the sample type (u8,
/// u16, f32 with NaN and infinities allowed) and the config (default, or
/// configs/samples.toml's crop and sizes), bytes 1-2 the width; the rest are the samples, the height what
/// they fill.
pub fn detect(data: &[u8]) {
    use std::cell::RefCell;
    thread_local! {
        static DETECTORS: RefCell<Vec<beadtrack_vision::Detector>> = RefCell::new({
            let samples = beadtrack_vision::DetectConfig::from_toml(include_str!("../../configs/samples.toml"))
                .expect("configs/samples.toml");
            [beadtrack_vision::DetectConfig::default(), samples]
                .into_iter()
                .map(|c| beadtrack_vision::Detector::new(c).expect("a valid config"))
                .collect()
        });
    }
    let [pick, w0, w1, samples @ ..] = data else { return };
    let width = usize::from(u16::from_le_bytes([*w0, *w1]) % 512).max(1);
    let frame = match pick % 3 {
        0 => {
            let height = samples.len() / width;
            Frame::from_vec(width, height, samples[..width * height].to_vec()).map(AnyFrame::U8)
        }
        1 => {
            let v: Vec<u16> = samples.chunks_exact(2).map(|c| u16::from_le_bytes([c[0], c[1]])).collect();
            let height = v.len() / width;
            Frame::from_vec(width, height, v[..width * height].to_vec()).map(AnyFrame::U16)
        }
        _ => {
            let v: Vec<f32> = samples.chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect();
            let height = v.len() / width;
            Frame::from_vec(width, height, v[..width * height].to_vec()).map(AnyFrame::F32)
        }
    };
    let Ok(frame) = frame else { return };
    DETECTORS.with(|d| {
        let mut d = d.borrow_mut();
        let det = &mut d[usize::from(pick / 3 % 2)];
        if let Ok(found) = det.detect_with_stages(&frame) {
            // A found bead has finite geometry.
            if found.found {
                assert!(found.orientation_deg.is_finite(), "a found bead at {}°", found.orientation_deg);
                let rect = found.rect.expect("a found bead has its rectangle");
                assert!(rect.vertices.iter().all(|v| v.x.is_finite() && v.y.is_finite()), "{rect:?}");
            }
        }
    });
}
