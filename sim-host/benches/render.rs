//! Camera throughput: frames per second of the raycasting renderer on one core.
//!
//! `cargo bench -p plan8-sim-host --bench render` (add `-- --quick` for a short run). Criterion
//! reports "thrpt" in elements/s: one element is one frame, so that number is frames/s. The
//! target is >= 2,000 frames/s at 64x64.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic, missing_docs)]

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use plan8_sim_host::dataset::record_motion;
use plan8_sim_host::{CameraConfig, Renderer, World};
use std::hint::black_box;

fn render(c: &mut Criterion) {
    // Poses of a real exploration trajectory, so the views are typical (seed < 1,000,000).
    let world = World::generate(7);
    let poses = record_motion(&world, 0, 64).unwrap().poses;
    let mut group = c.benchmark_group("render");
    group.throughput(Throughput::Elements(1));
    for (w, h) in [(64u32, 64u32), (128, 128)] {
        let mut renderer = Renderer::new(CameraConfig::with_resolution(w, h)).unwrap();
        let mut buf = vec![0u8; renderer.config().frame_bytes()];
        let mut i = 0;
        group.bench_function(BenchmarkId::new("frame", format!("{w}x{h}")), |b| {
            b.iter(|| {
                i = (i + 1) % poses.len();
                renderer
                    .render_into(&world, black_box(poses[i]), &mut buf)
                    .unwrap();
                black_box(&buf);
            })
        });
    }
    group.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(20);
    targets = render
}
criterion_main!(benches);
