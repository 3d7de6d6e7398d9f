//! Criterion benches of each stage at the camera sizes (320×256, 640×512, 1280×1024).
#![allow(missing_docs)]
use beadtrack_core::Frame;
use beadtrack_vision::canny::{self, CannyParams, CannyScratch, GradientNorm, NmsTies};
use beadtrack_vision::config::StretchConfig;
use beadtrack_vision::median::{self, MedianBorder, MedianScratch};
use beadtrack_vision::morphology::{self, AnchorConvention, MorphOp, MorphScratch, RectElement};
use beadtrack_vision::{DetectConfig, Detector, otsu, stretch};
use criterion::{Criterion, Throughput, criterion_group, criterion_main};

fn bench(c: &mut Criterion) {
    for (w, h) in [(320usize, 256usize), (640, 512), (1280, 1024)] {
        let frame = beadtrack_sim::synthetic::bench_frame(w, h, 0);
        let mut g = c.benchmark_group(format!("{w}x{h}"));
        g.throughput(Throughput::Elements((w * h) as u64));
        let cfg = StretchConfig::default();
        let mut ss = stretch::StretchScratch::default();
        let mut u8img = Frame::default();
        g.bench_function("stretch", |b| {
            b.iter(|| {
                let lim = stretch::stretch_limits_int(&frame.as_view(), &cfg, &mut ss);
                stretch::adjust_int_to_u8(&frame.as_view(), lim, &cfg, &mut ss, &mut u8img);
            })
        });
        let mut med = Frame::default();
        let mut ms = MedianScratch::default();
        g.bench_function("median3", |b| b.iter(|| median::median3(&u8img, MedianBorder::Replicate, &mut ms, &mut med)));
        let mut hist = [0u32; 256];
        g.bench_function("otsu", |b| {
            b.iter(|| {
                otsu::histogram_u8(&med, &mut hist);
                otsu::otsu_from_histogram(&hist)
            })
        });
        let level = otsu::otsu_from_histogram(&hist).level;
        let mut bin = Frame::default();
        otsu::binarize(&med, level, &mut bin);
        let mut morph_out = Frame::default();
        let mut mscr = MorphScratch::default();
        let se = RectElement { width: 5, height: 5, anchor: AnchorConvention::Matlab };
        g.bench_function("close5x5", |b| {
            b.iter(|| morphology::morph(&bin, MorphOp::Close, se, &mut mscr, &mut morph_out))
        });
        let mut edges = Frame::default();
        let mut cs = CannyScratch::default();
        let p = CannyParams {
            low: 0.4 * f64::from(level),
            high: f64::from(level),
            norm: GradientNorm::L1,
            ties: NmsTies::OpenCv,
        };
        g.bench_function("canny", |b| b.iter(|| canny::canny(&med, p, &mut cs, &mut edges)));
        let mut det = Detector::new(DetectConfig::default()).expect("default config is valid");
        g.bench_function("general_total", |b| b.iter(|| det.detect_u16(&frame)));
        g.finish();
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
