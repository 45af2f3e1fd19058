//! No heap allocation per frame by the distance map split over two
//! threads, once both threads' buffers have grown: counted over the whole
//! process (this binary holds this one test, so the harness has nothing
//! else to print while it counts).

use skelstream_distmap::{Helper, Mask, Method, Scratch, Spacing, distance_map_with};
use skelstream_runtime::process::{CountingAlloc, allocations};

#[global_allocator]
static A: CountingAlloc = CountingAlloc;

#[test]
fn the_two_thread_distance_map_allocates_nothing_per_frame() {
    let (w, h) = (1280, 720);
    // Textured frames: discs of foreground over noise, moving each frame.
    let frame = |k: usize, px: &mut [u8]| {
        let mut rng = 0x9E37_79B9_7F4A_7C15u64 ^ k as u64;
        for (i, p) in px.iter_mut().enumerate() {
            rng ^= rng << 13;
            rng ^= rng >> 7;
            rng ^= rng << 17;
            let (x, y) = ((i % w) as i64, (i / w) as i64);
            let (cx, cy) = (300 + 7 * k as i64, 360);
            let disc = (x - cx).pow(2) + (y - cy).pow(2) < 250 * 250;
            *p = (disc || rng % 100 < 40) as u8;
        }
    };
    let frames: Vec<Vec<u8>> = (0..=20)
        .map(|k| {
            let mut f = vec![0u8; w * h];
            frame(k, &mut f);
            f
        })
        .collect();
    let mut out = vec![0f32; w * h];
    let mut scratch = Scratch::new();
    let mut helper = Helper::spawn(|| {}).unwrap();
    let mut transform = |px: &[u8], helper: &mut Helper| {
        let mask = Mask::packed(px, w, h).unwrap();
        distance_map_with(
            Method::Edt,
            &mask,
            Spacing::UNIT,
            &mut out,
            &mut scratch,
            Some(helper),
        )
        .unwrap();
    };
    // The warm-up: both threads' buffers grow on the largest frame.
    helper.join_next();
    transform(&frames[0], &mut helper);
    let before = allocations();
    for f in &frames[1..] {
        transform(f, &mut helper);
    }
    let n = allocations() - before;
    assert_eq!(
        n,
        0,
        "{n} allocations in {} two-thread transforms",
        frames.len() - 1
    );
}
