//! Skeleton extraction + pruning + graph (each method) and the Reeb graph
//! on every mask of the corpus (`skelstream_bench::MASKS`) at 640×480,
//! 1280×720 and 1920×1080. Ids are `<method>/<mask>-<WxH>`.

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use skelstream_distmap::{
    Mask, Method as DistMethod, Scratch as DistScratch, Spacing, distance_map,
};
use skelstream_skeleton::{Graph, Method, Params, Scratch, skeletonize};
use std::hint::black_box;

fn bench(c: &mut Criterion) {
    let mut group = c.benchmark_group("skeleton");
    group.sample_size(10);
    group.warm_up_time(std::time::Duration::from_millis(500));
    group.measurement_time(std::time::Duration::from_secs(2));
    for (w, h) in skelstream_bench::RESOLUTIONS {
        for name in skelstream_bench::MASKS {
            let px = skelstream_bench::mask(name, w, h).unwrap();
            let mask = Mask::packed(&px, w, h).unwrap();
            let mut dist = vec![0f32; w * h];
            distance_map(
                DistMethod::Edt,
                &mask,
                Spacing::UNIT,
                &mut dist,
                &mut DistScratch::new(),
            )
            .unwrap();
            let size = format!("{name}-{w}x{h}");
            let (mut out, mut graph, mut scratch) =
                (vec![0u8; w * h], Graph::default(), Scratch::new());
            for method in Method::ALL {
                let params = Params {
                    method,
                    ..Params::default()
                };
                group.bench_function(BenchmarkId::new(method.name(), &size), |b| {
                    b.iter(|| {
                        skeletonize(&mask, &dist, &params, &mut out, &mut graph, &mut scratch)
                            .unwrap()
                    })
                });
            }
            group.bench_function(BenchmarkId::new("reeb", &size), |b| {
                b.iter(|| black_box(skelstream_skeleton::reeb::reeb_graph(&px, w, h).unwrap()))
            });
        }
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
