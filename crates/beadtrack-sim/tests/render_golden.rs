//! Every built-in scenario renders bit for bit as it did before the random
//! plates' realism (issue #23): new features are off unless a file asks.
#![allow(clippy::unwrap_used, clippy::panic)] // tests

use beadtrack_core::Pose;
use beadtrack_sim::{Simulator, library};

/// FNV-1a over the samples.
fn fnv(data: &[u16]) -> u64 {
    let mut h = 0xcbf2_9ce4_8422_2325u64;
    for v in data {
        for b in v.to_le_bytes() {
            h ^= u64::from(b);
            h = h.wrapping_mul(0x0100_0000_01b3);
        }
    }
    h
}

/// Hashes of the start frame and of one frame 30 mm on, seed 1, rendered
/// before issue #23 (commit 83f17f9).
const GOLDEN: &[(&str, u64, u64)] = &[
    ("seq1a", 0x44b57b816644ea29, 0xf25c2ad83b64e3bf),
    ("seq1b", 0x45ab1c277ca0181a, 0xb11b3a469cae2d0d),
    ("seq1c", 0xf89eeed2b0051623, 0xfb319a81f5f211ce),
    ("seq2a", 0xa17750ed91cc652e, 0xeb05ec44dd2a5223),
    ("seq2b", 0x2a834ffbf15941eb, 0xe0fe01029ff6f16f),
    ("seq2c", 0x1c672229924caa72, 0x0252f9a6690a0279),
    ("seq3", 0x985cbd55a4668c13, 0x2fb2aef21f595451),
    ("seq4", 0xbeba945e2afa1ca1, 0xdccd3150fced7d39),
    ("edge-end", 0x5c8080ac8ffb87c3, 0x375b720e6ec38030),
    ("shadow", 0x256a057f435fd93f, 0x61b8f2bba525bdcd),
    ("tight-arc", 0xabaebcdb29a906e8, 0x954e5b4dcbdca3cd),
    ("low-contrast", 0x9a0906f9c85aef49, 0xffb0d57bdc353224),
    ("vga-640", 0xb2a2056bc8628306, 0x97637cbd02dd5b7a),
    ("tapered", 0xdcd74579ba96fdfd, 0x5271b9a4ae27b44c),
];

#[test]
fn built_in_scenarios_render_as_before() {
    let mut printed = String::new();
    for (name, _) in library::BUILT_IN {
        let mut sim = Simulator::new(library::get(name).unwrap());
        let p = sim.start_pose(1);
        let a = fnv(sim.render(p, 1, 0).as_slice());
        let b = fnv(sim.render(Pose::new(p.x_mm + 30.0, p.y_mm + 3.0, p.theta_deg), 1, 7).as_slice());
        printed.push_str(&format!("    (\"{name}\", 0x{a:016x}, 0x{b:016x}),\n"));
        if let Some(&(_, ga, gb)) = GOLDEN.iter().find(|g| g.0 == *name) {
            assert_eq!((a, b), (ga, gb), "{name} renders differently");
        }
    }
    assert!(GOLDEN.len() == library::BUILT_IN.len(), "golden table:\n{printed}");
}
