//! Test files written from the published layouts, shared by the tests.
#![allow(clippy::unwrap_used)] // tests

use std::path::Path;

/// A PTW file from the published layout: `w`×`h`, `n` frames, pixel (x, y)
/// of frame k = x + 10 y + 100 k, the last `truncate` bytes cut; frame k
/// stamped `start_ms + 20 k` ms after midnight (0: no time).
pub fn write_ptw_timed(path: &Path, w: usize, h: usize, n: usize, truncate: usize, start_ms: u64) {
    let (main, fh) = (3476usize, 1016usize);
    let stride = fh + 2 * w * h;
    let mut b = vec![0u8; main + n * stride];
    b[..3].copy_from_slice(b"CED");
    b[5..9].copy_from_slice(b"5.60");
    b[11..15].copy_from_slice(&(main as u32).to_le_bytes());
    b[15..19].copy_from_slice(&(fh as u32).to_le_bytes());
    b[19..23].copy_from_slice(&((stride / 2) as u32).to_le_bytes());
    b[27..31].copy_from_slice(&(n as u32).to_le_bytes());
    b[377..379].copy_from_slice(&(w as u16).to_le_bytes());
    b[379..381].copy_from_slice(&(h as u16).to_le_bytes());
    for k in 0..n {
        if start_ms > 0 {
            let ms = (start_ms + 20 * k as u64) % 86_400_000;
            let head = &mut b[main + k * stride..];
            head[80] = (ms / 60_000 % 60) as u8;
            head[81] = (ms / 3_600_000) as u8;
            head[82] = (ms % 1000 / 10) as u8;
            head[83] = (ms / 1000 % 60) as u8;
            head[160] = (ms % 10) as u8;
        }
        for y in 0..h {
            for x in 0..w {
                let at = main + k * stride + fh + 2 * (y * w + x);
                b[at..at + 2].copy_from_slice(&((x + 10 * y + 100 * k) as u16).to_le_bytes());
            }
        }
    }
    b.truncate(b.len() - truncate);
    std::fs::write(path, b).unwrap();
}
