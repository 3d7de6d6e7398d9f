//! Render time per frame of the built-in scenarios.
#![allow(clippy::unwrap_used, missing_docs)]

use beadtrack_sim::{Simulator, library};
use criterion::{Criterion, criterion_group, criterion_main};

fn bench(c: &mut Criterion) {
    for name in ["seq1a", "seq2a", "seq3", "vga-640"] {
        let mut sim = Simulator::new(library::get(name).unwrap());
        let pose = sim.start_pose(0);
        let mut k = 0;
        c.bench_function(&format!("render/{name}"), |b| {
            b.iter(|| {
                k += 1;
                sim.render(pose, 0, k)
            })
        });
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
