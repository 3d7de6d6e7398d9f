//! The Aravis source against a genuine GigE Vision peer: Aravis's own fake
//! camera (`arv-fake-gv-camera-0.8`, Debian `aravis-tools`), which speaks
//! GVCP and GVSP over UDP. It runs on the loopback interface of a network
//! namespace the test makes (`unshare -n`), so that discovery never reaches
//! a real network. A missing tool is a failure that says what to install,
//! never a silent skip.
#![cfg(feature = "aravis")]
#![allow(clippy::unwrap_used, clippy::panic)] // tests

use std::process::Command;
use std::time::Duration;

use beadtrack_camera::aravis::{AravisCamera, AravisSettings, list};
use beadtrack_camera::{Camera, CameraError, Capture, Grab};

const IN_NETNS: &str = "BEADTRACK_TEST_IN_NETNS";

/// Runs the named test of this binary again, inside a fresh network
/// namespace with the fake camera on 127.0.0.1 (`extra` are its flags).
fn in_namespace_with_fake_camera(test: &str, extra: &str) {
    for tool in ["unshare", "ip", "arv-fake-gv-camera-0.8"] {
        let found = Command::new("sh").arg("-c").arg(format!("command -v {tool}")).output().unwrap().status.success();
        assert!(found, "`{tool}` is not installed: apt-get install aravis-tools iproute2 util-linux");
    }
    let me = std::env::current_exe().unwrap();
    let script = format!(
        "ip link set lo up && arv-fake-gv-camera-0.8 -i 127.0.0.1 -s GV07 {extra} & sleep 1; \
         {IN_NETNS}=1 \"{}\" --exact {test} --nocapture --test-threads 1; rc=$?; kill $! 2>/dev/null; exit $rc",
        me.display()
    );
    let out = Command::new("unshare").args(["-n", "sh", "-c", &script]).output().unwrap();
    let text = format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    eprintln!("{text}");
    assert!(out.status.success(), "in the namespace:\n{text}");
    assert!(text.contains("1 passed"), "the test did not run in the namespace:\n{text}");
}

#[test]
fn frames_from_the_fake_gige_camera_have_their_size_format_ids_and_timestamps() {
    if std::env::var_os(IN_NETNS).is_none() {
        return in_namespace_with_fake_camera(
            "frames_from_the_fake_gige_camera_have_their_size_format_ids_and_timestamps",
            "",
        );
    }
    let found = list().unwrap();
    assert!(found.iter().any(|c| c.id == "Aravis-Fake-GV07" && c.address == "127.0.0.1"), "{found:?}");
    let settings = AravisSettings {
        pixel_format: Some("Mono16".into()),
        region_px: Some([0, 0, 320, 256]),
        exposure_us: Some(2000.0),
        frame_rate_hz: Some(100.0),
        buffers: Some(8),
        packet_resend: None,
    };
    let cam = AravisCamera::open(Some("127.0.0.1"), &settings).unwrap();
    assert_eq!(cam.pixel_format(), "Mono16");
    assert!(cam.describe().contains("320x256 Mono16"), "{}", cam.describe());
    let capture = Capture::start(Box::new(cam));
    let mut frames = Vec::new();
    while frames.len() < 30 {
        frames.push(capture.next(Duration::from_secs(3)).unwrap());
    }
    for f in &frames {
        assert_eq!((f.frame.width(), f.frame.height(), f.frame.kind()), (320, 256, beadtrack_core::PixelKind::U16));
    }
    for w in frames.windows(2) {
        assert!(beadtrack_camera::capture::id_gap(w[0].frame_id, w[1].frame_id) < 1000, "{w:?}");
        assert_ne!(w[0].frame_id, w[1].frame_id);
        assert!(w[1].timestamp_ns > w[0].timestamp_ns, "timestamps go back");
    }
    let s = capture.stats();
    assert_eq!((s.camera_dropped, s.incomplete), (0, 0), "on loopback nothing is lost: {s:?}");
    // At 100 frames/s, the 30 frames span about 0.3 s of camera time.
    let span_s = (frames[29].timestamp_ns - frames[0].timestamp_ns) as f64 * 1e-9;
    assert!(span_s > 0.25 && span_s < 2.0, "{span_s} s");
}

#[test]
fn packet_loss_on_the_wire_shows_as_incomplete_or_dropped_frames() {
    if std::env::var_os(IN_NETNS).is_none() {
        // -r: the fake camera's GVSP packet-loss ratio.
        return in_namespace_with_fake_camera(
            "packet_loss_on_the_wire_shows_as_incomplete_or_dropped_frames",
            "-r 0.3",
        );
    }
    // Without resends, a frame with a lost packet is incomplete at once.
    let settings = AravisSettings { frame_rate_hz: Some(100.0), packet_resend: Some(false), ..Default::default() };
    let cam = AravisCamera::open(Some("127.0.0.1"), &settings).unwrap();
    let capture = Capture::start(Box::new(cam));
    let mut got = 0;
    let t = std::time::Instant::now();
    while got < 200 && t.elapsed() < Duration::from_secs(30) {
        if capture.next(Duration::from_secs(3)).is_ok() {
            got += 1;
        }
    }
    let s = capture.stats();
    eprintln!("10 % packet loss: {s:?}");
    assert!(s.incomplete + s.camera_dropped > 0, "10 % packet loss lost nothing: {s:?}");
}

#[test]
fn no_camera_and_a_format_the_camera_lacks_are_clear_errors() {
    if std::env::var_os(IN_NETNS).is_none() {
        return in_namespace_with_fake_camera("no_camera_and_a_format_the_camera_lacks_are_clear_errors", "");
    }
    let e = AravisCamera::open(Some("Nobody-Here-0000"), &AravisSettings::default()).err().unwrap();
    assert!(matches!(e, CameraError::NotFound(ref m) if m.contains("Nobody-Here-0000")), "{e:?}");
    let e = AravisCamera::open(
        Some("127.0.0.1"),
        &AravisSettings { pixel_format: Some("Mono14".into()), ..Default::default() },
    )
    .err()
    .unwrap();
    assert!(matches!(e, CameraError::Format(ref m) if m.contains("does not offer pixel format Mono14")), "{e:?}");
    let e = AravisCamera::open(
        Some("127.0.0.1"),
        &AravisSettings { pixel_format: Some("RGB8".into()), ..Default::default() },
    )
    .err()
    .unwrap();
    assert!(matches!(e, CameraError::Format(ref m) if m.contains("Mono8, Mono10")), "{e:?}");
    // A whole grab works after the refusals.
    let mut cam = AravisCamera::open(Some("127.0.0.1"), &AravisSettings::default()).unwrap();
    let grab = (0..20).find_map(|_| cam.grab(Duration::from_secs(1)).ok());
    assert!(matches!(grab, Some(Grab::Frame(_))), "{grab:?}");
}
