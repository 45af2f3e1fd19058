//! Every distance method on every mask of the corpus
//! (`skelstream_bench::MASKS`: sparse and dense figures, blobs,
//! salt-and-pepper, thresholded photographs) at 640×480, 1280×720 and
//! 1920×1080, beside a plain copy of the output buffer (the memory floor
//! the EDT is held to). Ids are `<method>/<mask>-<WxH>`. Brute force is
//! left out: it is the slow reference.

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use skelstream_distmap::{Mask, Method, Scratch, Spacing, distance_map};
use std::hint::black_box;

fn bench(c: &mut Criterion) {
    let mut group = c.benchmark_group("distmap");
    group.sample_size(20);
    group.warm_up_time(std::time::Duration::from_millis(500));
    group.measurement_time(std::time::Duration::from_secs(2));
    for (w, h) in skelstream_bench::RESOLUTIONS {
        let mut out = vec![0f32; w * h];
        let src = vec![1f32; w * h];
        group.throughput(Throughput::Elements((w * h) as u64));
        group.bench_function(BenchmarkId::new("memcpy-output", format!("{w}x{h}")), |b| {
            b.iter(|| out.copy_from_slice(black_box(&src)))
        });
        for name in skelstream_bench::MASKS {
            let px = skelstream_bench::mask(name, w, h).unwrap();
            let mask = Mask::packed(&px, w, h).unwrap();
            let mut scratch = Scratch::new();
            let size = format!("{name}-{w}x{h}");
            for method in [
                Method::Edt,
                Method::Cityblock,
                Method::Chessboard,
                Method::Chamfer34,
                Method::Chamfer5711,
                Method::Danielsson,
            ] {
                group.bench_function(BenchmarkId::new(method.name(), &size), |b| {
                    b.iter(|| {
                        distance_map(method, &mask, Spacing::UNIT, &mut out, &mut scratch).unwrap();
                        black_box(&out);
                    })
                });
            }
            let aniso = Spacing::new(1.0, 2.0).unwrap();
            group.bench_function(BenchmarkId::new("edt-spacing-1x2", &size), |b| {
                b.iter(|| distance_map(Method::Edt, &mask, aniso, &mut out, &mut scratch).unwrap())
            });
            let mut feat = vec![0u32; w * h];
            group.bench_function(BenchmarkId::new("edt-features", &size), |b| {
                b.iter(|| {
                    skelstream_distmap::edt::distance_with_features(
                        &mask,
                        Spacing::UNIT,
                        &mut out,
                        &mut feat,
                        &mut scratch,
                    )
                    .unwrap()
                })
            });
        }
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
