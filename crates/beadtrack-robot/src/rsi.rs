//! KUKA RobotSensorInterface (RSI) over UDP, sensor side, and its
//! controller side for the emulator (issue #7). The controller sends
//! `<Rob Type="KUKA">` with the actual Cartesian pose (`RIst X Y Z A B C`,
//! mm and degrees, A about z, B about y, C about x) and an `<IPOC>` stamp
//! every 4 ms (12 ms on some setups). The sensor must answer within the
//! cycle with `<Sen Type="...">` carrying `RKorr X Y Z A B C` and the same
//! IPOC. The element names come from the controller's
//! `RSI_EthernetConfig.xml`, so they are configurable; the defaults are
//! those of KUKA's examples (`SENTYPE` `ImFree`, `RIst`, `RKorr`, `IPOC`).

use std::fmt::Write as _;

use nalgebra::{UnitQuaternion, Vector3};
use quick_xml::events::{BytesStart, Event};
use serde::{Deserialize, Serialize};

use crate::cell::{BasePose, Cell};
use crate::emulator::{ControllerProtocol, Correction, Reply};
use crate::governor::Output;
use crate::link::{Packet, Protocol};

/// How `RKorr` is applied by the controller's RSI object (`POSCORR`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum RsiCorrection {
    /// Each RKorr is added to the pose every cycle (an increment).
    Relative,
    /// RKorr is the offset from the pose at the start.
    Absolute,
}

/// The names in the controller's `RSI_EthernetConfig.xml`.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(default, deny_unknown_fields)]
pub struct RsiConfig {
    /// `SENTYPE`: the `Type` of the `<Sen>` reply.
    pub sen_type: String,
    /// The element with the actual Cartesian pose (`DEF_RIst`).
    pub pose_element: String,
    /// The correction element (`RKorr.X` ... `RKorr.C`).
    pub correction_element: String,
    /// The stamp element.
    pub ipoc_element: String,
    /// How the controller applies the correction.
    pub correction: RsiCorrection,
}

impl Default for RsiConfig {
    fn default() -> Self {
        RsiConfig {
            sen_type: "ImFree".into(),
            pose_element: "RIst".into(),
            correction_element: "RKorr".into(),
            ipoc_element: "IPOC".into(),
            correction: RsiCorrection::Relative,
        }
    }
}

/// KUKA's A, B, C (degrees; A about z, B about y, C about x, applied z-y-x) as a rotation.
pub fn abc_to_rotation(a: f64, b: f64, c: f64) -> UnitQuaternion<f64> {
    UnitQuaternion::from_euler_angles(c.to_radians(), b.to_radians(), a.to_radians())
}

/// A rotation as KUKA's A, B, C, degrees.
pub fn rotation_to_abc(q: &UnitQuaternion<f64>) -> [f64; 3] {
    let (roll, pitch, yaw) = q.euler_angles();
    [yaw.to_degrees(), pitch.to_degrees(), roll.to_degrees()]
}

/// The six values and the stamp of one RSI packet.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Frame6 {
    values: [f64; 6],
    ipoc: u64,
}

fn name_is(e: &BytesStart<'_>, name: &str) -> bool {
    e.name().as_ref() == name
}

fn read_xyzabc(e: &BytesStart<'_>, what: &str) -> Result<[f64; 6], String> {
    let mut v = [f64::NAN; 6];
    for attr in e.attributes() {
        let attr = attr.map_err(|err| format!("<{what}>: {err}"))?;
        let i = match attr.key.as_ref() {
            "X" => 0,
            "Y" => 1,
            "Z" => 2,
            "A" => 3,
            "B" => 4,
            "C" => 5,
            _ => continue,
        };
        let text: &str = &attr.value;
        v[i] = text.trim().parse().map_err(|_| format!("<{what}>: `{text}` is not a number"))?;
    }
    if let Some(i) = v.iter().position(|x| !x.is_finite()) {
        return Err(format!("<{what}>: {} is missing or not finite", ["X", "Y", "Z", "A", "B", "C"][i]));
    }
    if v[..3].iter().any(|x| x.abs() > 1e5) || v[3..].iter().any(|x| x.abs() > 720.0) {
        return Err(format!("<{what}>: {v:?} is out of range (100 m, 720 degrees)"));
    }
    Ok(v)
}

/// Parses `<root Type=...>` with the six-value element `six` and the stamp `ipoc`.
fn parse(bytes: &[u8], root: &str, root_type: Option<&str>, six: &str, ipoc: &str) -> Result<Frame6, String> {
    let text = std::str::from_utf8(bytes).map_err(|_| "not UTF-8 text".to_string())?;
    let mut reader = quick_xml::Reader::from_str(text);
    let mut depth = 0usize;
    let mut values = None;
    let mut stamp = None;
    let mut in_ipoc = false;
    let mut seen_root = false;
    loop {
        let event =
            reader.read_event().map_err(|e| format!("invalid XML at byte {}: {e}", reader.buffer_position()))?;
        match event {
            Event::Start(ref e) | Event::Empty(ref e) if !seen_root => {
                if !name_is(e, root) {
                    return Err(format!("the root element is not <{root}>"));
                }
                if let Some(t) = root_type {
                    let got = e.attributes().flatten().find(|a| a.key.as_ref() == "Type").map(|a| a.value.into_owned());
                    if got.as_deref() != Some(t) {
                        return Err(format!("<{root} Type={got:?}>: expected Type=\"{t}\""));
                    }
                }
                seen_root = true;
                if matches!(event, Event::Empty(_)) {
                    break;
                }
                depth = 1;
            }
            Event::Start(e) => {
                if depth == 1 && name_is(&e, six) {
                    values = Some(read_xyzabc(&e, six)?);
                }
                in_ipoc = depth == 1 && name_is(&e, ipoc);
                depth += 1;
                if depth > 16 {
                    return Err("elements nested too deep".into());
                }
            }
            Event::Empty(e) if depth == 1 && name_is(&e, six) => {
                values = Some(read_xyzabc(&e, six)?);
            }
            Event::Text(t) if in_ipoc => {
                let s: &str = &t;
                stamp =
                    Some(s.trim().parse::<u64>().map_err(|_| format!("<{ipoc}>{s}</{ipoc}> is not a whole number"))?);
            }
            Event::End(_) => {
                in_ipoc = false;
                depth = depth.saturating_sub(1);
                if depth == 0 {
                    break;
                }
            }
            Event::Eof => break,
            _ => {}
        }
    }
    if !seen_root {
        return Err(format!("no <{root}> element"));
    }
    Ok(Frame6 {
        values: values.ok_or_else(|| format!("no <{six}> element"))?,
        ipoc: stamp.ok_or_else(|| format!("no <{ipoc}> element"))?,
    })
}

fn base_of(v: &[f64; 6]) -> BasePose {
    BasePose { pos_mm: Vector3::new(v[0], v[1], v[2]), orient: abc_to_rotation(v[3], v[4], v[5]) }
}

/// Share of the gap between the increments sent and `RIst` made up per cycle (relative mode).
const RSI_RESYNC_PER_CYCLE: f64 = 0.05;

/// The RSI protocol for [`crate::link::StreamLink`].
#[derive(Debug)]
pub struct Rsi {
    config: RsiConfig,
    /// The per-cycle clamp, mm: no increment is longer.
    max_step_mm: f64,
    /// The pose target last sent (relative mode sends the difference).
    last_target: Option<BasePose>,
    /// The controller's pose at the start (absolute mode).
    start: Option<BasePose>,
}

impl Rsi {
    /// The protocol with `config`, each increment at most `max_step_mm` long
    /// (the link's per-cycle clamp: `max_speed_mm_s` times the cycle).
    pub fn new(config: RsiConfig, max_step_mm: f64) -> Rsi {
        Rsi { config, max_step_mm, last_target: None, start: None }
    }
}

fn wrap(a: f64) -> f64 {
    (a + 180.0).rem_euclid(360.0) - 180.0
}

impl Protocol for Rsi {
    fn decode(&mut self, bytes: &[u8]) -> Result<Packet, String> {
        let c = &self.config;
        let f = parse(bytes, "Rob", None, &c.pose_element, &c.ipoc_element)?;
        let pose = base_of(&f.values);
        if self.start.is_none() {
            self.start = Some(pose);
            self.last_target = Some(pose);
        }
        Ok(Packet { seq: f.ipoc, pose })
    }

    fn encode(&mut self, packet: &Packet, out: Output, cell: &Cell, _age_ms: u32, buf: &mut Vec<u8>) {
        // The correction: the target's change since the last reply (relative), or its
        // offset from the start (absolute), in the base frame; A about z only.
        let target = match out {
            Output::Pose(p) => {
                let mut b = cell.to_base(p);
                // Keep the controller's own height and tilt: beadtrack corrects x, y and A.
                if let Some(s) = self.start {
                    b.pos_mm.z = s.pos_mm.z;
                }
                Some(b)
            }
            Output::Lateral(_) => None,
        };
        let k = match (target, self.config.correction) {
            (Some(t), RsiCorrection::Relative) => {
                let last = self.last_target.unwrap_or(t);
                self.last_target = Some(t);
                // The target's step, plus a small share of the gap between where the
                // increments sent so far should have put the robot and where it is: an
                // increment whose reply was lost or late is made up within some tens of
                // cycles, and a controller that lags a few cycles does not overshoot.
                let drift = last.pos_mm - packet.pose.pos_mm;
                let mut d = t.pos_mm - last.pos_mm + RSI_RESYNC_PER_CYCLE * drift;
                let len = d.xy().norm();
                if len > self.max_step_mm {
                    d.x *= self.max_step_mm / len;
                    d.y *= self.max_step_mm / len;
                }
                [d.x, d.y, d.z, wrap(t.yaw_deg() - last.yaw_deg()), 0.0, 0.0]
            }
            (Some(t), RsiCorrection::Absolute) => {
                let s = self.start.unwrap_or(t);
                let d = t.pos_mm - s.pos_mm;
                [d.x, d.y, d.z, wrap(t.yaw_deg() - s.yaw_deg()), 0.0, 0.0]
            }
            (None, _) => [0.0; 6],
        };
        let k = k.map(|v| if v.is_finite() { v } else { 0.0 });
        let c = &self.config;
        let mut s = String::with_capacity(200);
        let _ = write!(
            s,
            "<Sen Type=\"{}\"><EStr>beadtrack</EStr><{} X=\"{:.4}\" Y=\"{:.4}\" Z=\"{:.4}\" A=\"{:.4}\" B=\"{:.4}\" C=\"{:.4}\" /><{}>{}</{}></Sen>",
            c.sen_type,
            c.correction_element,
            k[0],
            k[1],
            k[2],
            k[3],
            k[4],
            k[5],
            c.ipoc_element,
            packet.seq,
            c.ipoc_element
        );
        buf.extend_from_slice(s.as_bytes());
    }

    fn is_restart(&self, last: u64, seq: u64) -> bool {
        // IPOC counts milliseconds: a reordered packet is a cycle or two old;
        // more than 200 ms back is a new RSI session.
        last.saturating_sub(seq) > 200
    }

    fn on_restart(&mut self) {
        self.start = None;
        self.last_target = None;
    }
}

/// The RSI controller side, for the emulator.
#[derive(Debug)]
pub struct RsiController {
    /// Element names.
    pub config: RsiConfig,
    /// The IPOC of the first packet.
    pub first_ipoc: u64,
    /// IPOC step per cycle (the cycle in ms).
    pub ipoc_step: u64,
    /// Absolute mode: the pose at the start.
    start: Option<BasePose>,
}

impl RsiController {
    /// A controller with `config`, stamping 123456, 123460, ...
    pub fn new(config: RsiConfig, ipoc_step: u64) -> RsiController {
        RsiController { config, first_ipoc: 123_456, ipoc_step, start: None }
    }
}

impl ControllerProtocol for RsiController {
    fn robot_packet(&mut self, seq: u64, _tm_ms: u32, pose: &BasePose, _running: bool) -> Vec<u8> {
        if self.start.is_none() {
            self.start = Some(*pose);
        }
        let [a, b, c] = rotation_to_abc(&pose.orient);
        let p = pose.pos_mm;
        let ipoc = self.first_ipoc.saturating_add(seq.saturating_sub(1).saturating_mul(self.ipoc_step));
        let cfg = &self.config;
        format!(
            "<Rob Type=\"KUKA\"><{e} X=\"{:.4}\" Y=\"{:.4}\" Z=\"{:.4}\" A=\"{a:.4}\" B=\"{b:.4}\" C=\"{c:.4}\" /><Delay D=\"0\" /><{i}>{ipoc}</{i}></Rob>",
            p.x,
            p.y,
            p.z,
            e = cfg.pose_element,
            i = cfg.ipoc_element,
        )
        .into_bytes()
    }

    fn parse_reply(&mut self, bytes: &[u8]) -> Result<Reply, String> {
        let cfg = &self.config;
        let f = parse(bytes, "Sen", Some(&cfg.sen_type), &cfg.correction_element, &cfg.ipoc_element)?;
        let seq = f.ipoc.checked_sub(self.first_ipoc).map_or(0, |d| (d / self.ipoc_step.max(1)).saturating_add(1));
        let v = f.values;
        let correction = match cfg.correction {
            RsiCorrection::Relative => Correction::Increment([v[0], v[1], v[2], v[3]]),
            RsiCorrection::Absolute => {
                let s = self.start.unwrap_or(BasePose { pos_mm: Vector3::zeros(), orient: UnitQuaternion::identity() });
                Correction::Target(BasePose {
                    pos_mm: s.pos_mm + Vector3::new(v[0], v[1], v[2]),
                    orient: UnitQuaternion::from_axis_angle(&Vector3::z_axis(), v[3].to_radians()) * s.orient,
                })
            }
        };
        Ok(Reply { echo: Some(seq), correction })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn packets_parse_and_bad_ones_are_named() {
        let rob = br#"<Rob Type="KUKA"><RIst X="1.50" Y="-2.00" Z="300.00" A="90.00" B="0.00" C="180.00" /><RSol X="0" Y="0" Z="0" A="0" B="0" C="0" /><Delay D="0" /><IPOC>123460</IPOC></Rob>"#;
        let f = parse(rob, "Rob", None, "RIst", "IPOC").unwrap();
        assert_eq!(f.ipoc, 123_460);
        assert_eq!(f.values, [1.5, -2.0, 300.0, 90.0, 0.0, 180.0]);
        for (bad, why) in [
            (&b"<Rob><RIst X=\"1\" Y=\"2\" Z=\"3\" A=\"0\" B=\"0\" C=\"0\"/></Rob>"[..], "no <IPOC>"),
            (b"<Rob><IPOC>5</IPOC></Rob>", "no <RIst>"),
            (b"<Rob><RIst X=\"1\" Y=\"2\" Z=\"3\" A=\"0\" B=\"0\"/><IPOC>5</IPOC></Rob>", "C is missing"),
            (
                b"<Rob><RIst X=\"nan\" Y=\"2\" Z=\"3\" A=\"0\" B=\"0\" C=\"0\"/><IPOC>5</IPOC></Rob>",
                "X is missing or not finite",
            ),
            (
                b"<Rob><RIst X=\"1\" Y=\"2\" Z=\"3\" A=\"0\" B=\"0\" C=\"0\"/><IPOC>-5</IPOC></Rob>",
                "not a whole number",
            ),
            (b"<Rob><RIst X=\"1\"", "invalid XML"),
            (b"<Sen/>", "root element is not <Rob>"),
            (b"\xff\xfe", "not UTF-8"),
        ] {
            let e = parse(bad, "Rob", None, "RIst", "IPOC").unwrap_err();
            assert!(e.contains(why), "{e} (wanted {why})");
        }
        let e = parse(
            br#"<Sen Type="Other"><RKorr X="0" Y="0" Z="0" A="0" B="0" C="0"/><IPOC>1</IPOC></Sen>"#,
            "Sen",
            Some("ImFree"),
            "RKorr",
            "IPOC",
        )
        .unwrap_err();
        assert!(e.contains("expected Type"), "{e}");
    }

    #[test]
    fn abc_round_trips() {
        for abc in [[0.0, 0.0, 0.0], [30.0, 10.0, -170.0], [-90.0, 45.0, 179.0]] {
            let back = rotation_to_abc(&abc_to_rotation(abc[0], abc[1], abc[2]));
            for i in 0..3 {
                assert!(wrap(back[i] - abc[i]).abs() < 1e-9, "{abc:?} -> {back:?}");
            }
        }
    }

    #[test]
    fn replies_echo_the_ipoc_and_carry_the_increment() {
        let mut rsi = Rsi::new(RsiConfig::default(), 1.0);
        let cell = Cell::default();
        let start = cell.to_base(beadtrack_core::Pose::new(0.0, 0.0, 0.0));
        let [a, b, c] = rotation_to_abc(&start.orient);
        let rob = format!(
            "<Rob Type=\"KUKA\"><RIst X=\"0\" Y=\"0\" Z=\"300\" A=\"{a}\" B=\"{b}\" C=\"{c}\" /><IPOC>777</IPOC></Rob>"
        );
        let p = rsi.decode(rob.as_bytes()).unwrap();
        let mut buf = Vec::new();
        rsi.encode(&p, Output::Pose(beadtrack_core::Pose::new(0.25, -0.5, 1.0)), &cell, 0, &mut buf);
        let mut ctl = RsiController::new(RsiConfig::default(), 4);
        ctl.first_ipoc = 777;
        let r = ctl.parse_reply(&buf).unwrap();
        assert_eq!(r.echo, Some(1));
        let Correction::Increment(d) = r.correction else { panic!() };
        assert!((d[0] - 0.25).abs() < 1e-4 && (d[1] + 0.5).abs() < 1e-4 && (d[3] - 1.0).abs() < 1e-4, "{d:?}");
    }
}
