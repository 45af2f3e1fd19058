//! The exact Euclidean distance transform in linear time
//! (Felzenszwalb & Huttenlocher, "Distance Transforms of Sampled Functions",
//! 2012), with anisotropic pixel spacing and an optional feature transform.
//!
//! 1. Columns: `g(y, x)`, the number of rows to the nearest background pixel
//!    of column x, by a forward and a backward pass. Both passes run a whole
//!    row at a time (never down a strided column, which aliases in the cache
//!    at power-of-two widths), and vectorise.
//! 2. Rows: `D²(y, x) = min over x' of (sc·(x − x'))² + (sr·g(y, x'))²`, the
//!    lower envelope of parabolas. Only foreground runs are worked on: a run
//!    that lies between two background pixels of its row cannot be closer to
//!    a column outside them than to those two pixels, so each run is solved
//!    on its own columns plus its two bounding background pixels, and the
//!    work is proportional to the foreground.
//!
//! The column passes run to the end first (the backward one writes the
//! u16 column buffer back), so every row is then independent: with a
//! [`Helper`], two threads take chunks of rows, each writing only its own
//! rows of the output. With unit spacing, a whole row first takes a vectorised brute
//! force over shifts that grow until no column can be nearer, sixteen
//! columns at a time in 16-bit lanes up to 253 px, eight in f32 lanes
//! beyond (a pixel costs about its distance, background nothing;
//! runs are not looked for, which on textured masks of hundreds of short
//! runs a row is most of the cost); pixels further than [`MAX_WINDOW`] go,
//! with their runs, to the envelope, which leaves out every parabola whose
//! apex is above the distance to the run's ends (inside a wide limb,
//! nearly all of them).
//! Both passes work only on the foreground's bounding box plus a one-pixel
//! frame of background; the rest of the image is written as background.
//! The whole transform is compiled twice, for the baseline CPU and for AVX2,
//! chosen at run time.
//!
//! Its speed against OpenCV's exact transform and a copy of its output, on
//! every mask of the corpus: `bench/README.md`. The brute force makes a
//! pixel's cost grow with its distance: at 1080p, inside wide limbs and
//! blobs, that is what is left to win.
//!
//! For unit spacing every squared distance is an integer computed exactly in
//! f64 (a parabola crossing is only used to choose between two candidates
//! whose values at the integer column are then computed exactly, and two
//! candidates can only be confused when they tie), so [`squared`] returns the
//! exact integer squared distances.

use std::marker::PhantomData;
use std::ops::Range;
use std::sync::atomic::{AtomicUsize, Ordering};

use crate::runs::{bounding_box, runs};
use crate::{DistMapError, Helper, Mask, Scratch, Spacing, check_output, ensure};

/// `g` of a column without any background pixel (so images are limited to
/// 65 534 rows and columns).
const G_INF: u16 = u16::MAX;
/// Feature value of a pixel that has no nearest background pixel.
pub const NO_FEATURE: u32 = u32::MAX;
/// Squared distance of a pixel that has no nearest background pixel.
pub const UNREACHABLE: u32 = u32::MAX;
/// Rows a thread takes at a time when the row pass is split over two.
const CHUNK_ROWS: usize = 8;

/// Exact Euclidean distance with pixel spacing.
pub fn distance(
    mask: &Mask,
    spacing: Spacing,
    out: &mut [f32],
    scratch: &mut Scratch,
) -> Result<(), DistMapError> {
    distance_with(mask, spacing, out, scratch, None)
}

/// [`distance`], with the row pass split between this thread and `helper`
/// (when given): the same result.
pub fn distance_with(
    mask: &Mask,
    spacing: Spacing,
    out: &mut [f32],
    scratch: &mut Scratch,
    helper: Option<&mut Helper>,
) -> Result<(), DistMapError> {
    check_output(mask, out.len())?;
    let w = mask.width();
    // sqrt in f32 of an exact f32 equals sqrt in f64 rounded to f32: a
    // double rounding from 53 bits is innocuous for sqrt (53 >= 2*24 + 2).
    let sink = ValueSink {
        out: Shared::new(out),
        w,
        from_f64: |v: f64| v.sqrt() as f32,
        from_f32: f32::sqrt,
    };
    transform(mask, spacing, scratch, helper, &sink)
}

/// Exact squared Euclidean distance for unit spacing, as integers
/// ([`UNREACHABLE`] where there is no background pixel).
pub fn squared(mask: &Mask, out: &mut [u32], scratch: &mut Scratch) -> Result<(), DistMapError> {
    check_output(mask, out.len())?;
    const MAX: usize = 46_340; // w² + h² must fit in u32
    if mask.width() > MAX || mask.height() > MAX {
        return Err(DistMapError::TooLarge {
            width: mask.width(),
            height: mask.height(),
            max: MAX,
        });
    }
    let w = mask.width();
    let from_f64 = |v: f64| if v.is_finite() { v as u32 } else { UNREACHABLE };
    let sink = ValueSink {
        out: Shared::new(out),
        w,
        from_f64,
        from_f32: |v: f32| v as u32,
    };
    transform(mask, Spacing::UNIT, scratch, None, &sink)
}

/// Squared Euclidean distance with pixel spacing, in f64 (+inf where there
/// is no background pixel).
pub fn squared_f64(
    mask: &Mask,
    spacing: Spacing,
    out: &mut [f64],
    scratch: &mut Scratch,
) -> Result<(), DistMapError> {
    check_output(mask, out.len())?;
    let w = mask.width();
    let sink = ValueSink {
        out: Shared::new(out),
        w,
        from_f64: |v: f64| v,
        from_f32: |v: f32| v as f64,
    };
    transform(mask, spacing, scratch, None, &sink)
}

/// Distance and feature transform: `features[i]` is the index `y * width + x`
/// of a nearest background pixel of pixel `i` (itself on background), or
/// [`NO_FEATURE`] when the mask has no background pixel.
pub fn distance_with_features(
    mask: &Mask,
    spacing: Spacing,
    out: &mut [f32],
    features: &mut [u32],
    scratch: &mut Scratch,
) -> Result<(), DistMapError> {
    check_output(mask, out.len())?;
    check_output(mask, features.len())?;
    let w = mask.width();
    let sink = FeatureSink {
        out: Shared::new(out),
        features: Shared::new(features),
        w,
    };
    transform(mask, spacing, scratch, None, &sink)
}

/// An output shared by the threads of one transform, which write disjoint
/// rows: a row's slice is made only for the call that writes it.
struct Shared<'a, T> {
    ptr: *mut T,
    len: usize,
    _out: PhantomData<&'a mut [T]>,
}

// SAFETY: it only hands out slices of rows that one thread at a time
// writes (the contract of `Sink`), so sharing it is sharing `&mut [T]`
// split by rows.
unsafe impl<T: Send> Sync for Shared<'_, T> {}

impl<'a, T> Shared<'a, T> {
    fn new(out: &'a mut [T]) -> Self {
        Shared {
            ptr: out.as_mut_ptr(),
            len: out.len(),
            _out: PhantomData,
        }
    }

    /// The `n` values from `i`.
    ///
    /// SAFETY: no other slice of `self` that overlaps them is alive: the
    /// caller is the one thread that writes their row.
    #[allow(clippy::mut_from_ref)]
    #[inline(always)]
    unsafe fn slice(&self, i: usize, n: usize) -> &mut [T] {
        assert!(i <= self.len && n <= self.len - i);
        // SAFETY: in bounds (checked), and not aliased (the caller's part).
        unsafe { std::slice::from_raw_parts_mut(self.ptr.add(i), n) }
    }
}

/// Where the results go. Background pixels are written by `background`
/// (columns `a..b` of row y);
/// each foreground run of row y, from column x, by `run(y, x, d², features)`
/// (features only when `FEATURES`). A sink is shared by the threads of one
/// transform: each row is written by one of them only ([`rows`]).
trait Sink: Sync {
    const FEATURES: bool;
    fn background(&self, y: usize, a: usize, b: usize);
    fn run(&self, y: usize, x: usize, d2: &[f64], features: &[u32]);
    /// A run whose squared distances are integers held exactly in f32.
    fn run_f32(&self, y: usize, x: usize, d2: &[f32]);
}

/// One value per pixel, converted from the squared distance: `from_f64`
/// for the envelope's results, `from_f32` for the window's (exact integers).
struct ValueSink<'a, T, F, G> {
    out: Shared<'a, T>,
    w: usize,
    from_f64: F,
    from_f32: G,
}

// Every write below is of row y, which only the calling thread writes.
impl<T, F, G> Sink for ValueSink<'_, T, F, G>
where
    T: Copy + Default + Send,
    F: Fn(f64) -> T + Sync,
    G: Fn(f32) -> T + Sync,
{
    const FEATURES: bool = false;
    fn background(&self, y: usize, a: usize, b: usize) {
        // SAFETY: row y is this thread's.
        unsafe { self.out.slice(y * self.w + a, b - a) }.fill(T::default());
    }
    #[inline(always)]
    fn run(&self, y: usize, x: usize, d2: &[f64], _: &[u32]) {
        // SAFETY: row y is this thread's.
        let row = unsafe { self.out.slice(y * self.w + x, d2.len()) };
        for (o, &v) in row.iter_mut().zip(d2) {
            *o = (self.from_f64)(v);
        }
    }
    #[inline(always)]
    fn run_f32(&self, y: usize, x: usize, d2: &[f32]) {
        // SAFETY: row y is this thread's.
        let row = unsafe { self.out.slice(y * self.w + x, d2.len()) };
        for (o, &v) in row.iter_mut().zip(d2) {
            *o = (self.from_f32)(v);
        }
    }
}

struct FeatureSink<'a> {
    out: Shared<'a, f32>,
    features: Shared<'a, u32>,
    w: usize,
}
impl Sink for FeatureSink<'_> {
    const FEATURES: bool = true;
    fn run_f32(&self, _: usize, _: usize, _: &[f32]) {
        unreachable!("features always take the envelope, which knows the nearest column")
    }
    fn background(&self, y: usize, a: usize, b: usize) {
        let (w, n) = (self.w, b - a);
        // SAFETY: row y is this thread's.
        let (out, features) = unsafe {
            (
                self.out.slice(y * w + a, n),
                self.features.slice(y * w + a, n),
            )
        };
        out.fill(0.0);
        for (x, f) in features.iter_mut().enumerate() {
            *f = (y * w + a + x) as u32;
        }
    }
    fn run(&self, y: usize, x: usize, d2: &[f64], features: &[u32]) {
        let i = y * self.w + x;
        // SAFETY: row y is this thread's.
        let (out, feats) = unsafe {
            (
                self.out.slice(i, d2.len()),
                self.features.slice(i, d2.len()),
            )
        };
        for (o, &v) in out.iter_mut().zip(d2) {
            *o = v.sqrt() as f32;
        }
        feats.copy_from_slice(features);
    }
}

/// The column passes' results, which the row pass reads: `g` (and the
/// nearest background row, for features) of every pixel of the box.
struct Columns<'a> {
    mask: &'a Mask<'a>,
    g: &'a [u16],
    nearest_row: &'a [u32],
    /// The box widened by one pixel: columns `cx0..cx1`, rows `ry0..ry1`.
    cx0: usize,
    cx1: usize,
    ry0: usize,
    ry1: usize,
    sr2: f64,
    sc2: f64,
    unit: bool,
}

/// The row pass's buffers, one set per thread.
struct RowBufs<'s> {
    window16: &'s mut [u16],
    window: &'s mut [f32],
    speculated: &'s mut [f32],
    feats: &'s mut [u32],
    f: &'s mut [f64],
    d2: &'s mut [f64],
    z: &'s mut [[f64; 2]],
    v: &'s mut [usize],
    arg: &'s mut [usize],
}

impl<'s> RowBufs<'s> {
    /// The buffers of rows of `cw` columns, from the fields of a
    /// [`Scratch`] that the column passes do not use.
    #[allow(clippy::too_many_arguments)]
    fn new(
        u16_b: &'s mut Vec<u16>,
        u32_c: &'s mut Vec<u32>,
        f64_b: &'s mut Vec<f64>,
        f64x2: &'s mut Vec<[f64; 2]>,
        usize_a: &'s mut Vec<usize>,
        usize_b: &'s mut Vec<usize>,
        f32_a: &'s mut Vec<f32>,
        cw: usize,
        features: bool,
    ) -> Self {
        let window16 = ensure(u16_b, window16_len(cw), 0);
        let feats = ensure(u32_c, if features { cw } else { 0 }, 0);
        let (f, d2) = ensure(f64_b, 2 * cw, 0.0).split_at_mut(cw);
        let window = ensure(f32_a, window_len(cw), f32::INFINITY);
        let (window, speculated) = window.split_at_mut(window_len(cw) - (cw + LANES16));
        RowBufs {
            window16,
            window,
            speculated,
            feats,
            f,
            d2,
            z: ensure(f64x2, cw + 1, [0.0, 1.0]),
            v: ensure(usize_a, cw, 0),
            arg: ensure(usize_b, cw, 0),
        }
    }

    /// The buffers of a whole [`Scratch`] (the helper's).
    fn of(s: &'s mut Scratch, cw: usize, features: bool) -> Self {
        let Scratch {
            u16_b,
            u32_c,
            f64_b,
            f64x2,
            usize_a,
            usize_b,
            f32_a,
            ..
        } = s;
        Self::new(
            u16_b, u32_c, f64_b, f64x2, usize_a, usize_b, f32_a, cw, features,
        )
    }
}

/// Runs the transform, handing the results to `sink` row by row: the
/// column passes here, the row pass here or split with `helper`.
fn transform<S: Sink>(
    mask: &Mask,
    spacing: Spacing,
    scratch: &mut Scratch,
    helper: Option<&mut Helper>,
    sink: &S,
) -> Result<(), DistMapError> {
    let spacing = Spacing::new(spacing.row, spacing.col)?;
    let (w, h) = (mask.width(), mask.height());
    if w == 0 || h == 0 {
        return Ok(());
    }
    if w >= G_INF as usize || h >= G_INF as usize {
        return Err(DistMapError::TooLarge {
            width: w,
            height: h,
            max: G_INF as usize - 1,
        });
    }
    let Scratch {
        u8_a,
        u16_a,
        u16_b,
        u32_b,
        u32_c,
        f64_b,
        f64x2,
        usize_a,
        usize_b,
        f32_a,
        ..
    } = scratch;
    // Everything outside the foreground's bounding box is background: the
    // transform works on the box widened by one pixel (clipped to the
    // image), whose frame, where it lies inside the image, is background
    // and shields the box from the rest, and the other rows and columns are
    // written as background. A silhouette's box is often a small part of
    // the frame.
    let Some((x0, x1, y0, y1)) = bounding_box(mask, ensure(u8_a, w, 0)) else {
        for y in 0..h {
            sink.background(y, 0, w);
        }
        return Ok(());
    };
    let (cx0, cx1) = (x0.saturating_sub(1), (x1 + 1).min(w));
    let (ry0, ry1) = (y0.saturating_sub(1), (y1 + 1).min(h));
    let (cw, rh) = (cx1 - cx0, ry1 - ry0);
    let g = ensure(u16_a, cw * rh, 0);
    let nearest_row = ensure(u32_b, if S::FEATURES { cw * rh } else { 0 }, 0);
    column_passes(mask, (cx0, cx1, ry0), g, nearest_row);
    let cols = Columns {
        mask,
        g,
        nearest_row,
        cx0,
        cx1,
        ry0,
        ry1,
        sr2: spacing.row * spacing.row,
        sc2: spacing.col * spacing.col,
        unit: spacing.is_unit(),
    };
    let mut mine = RowBufs::new(
        u16_b,
        u32_c,
        f64_b,
        f64x2,
        usize_a,
        usize_b,
        f32_a,
        cw,
        S::FEATURES,
    );
    match helper {
        Some(helper) if cw * rh >= helper.min_pixels() => {
            // Rows are independent now: each thread takes the next chunk
            // of them until none is left, so neither waits for the other
            // but for the last chunk.
            let next = AtomicUsize::new(0);
            let work = |bufs: &mut RowBufs| {
                loop {
                    let a = next.fetch_add(1, Ordering::Relaxed) * CHUNK_ROWS;
                    if a >= h {
                        break;
                    }
                    // Row y is written by the thread that took its chunk only.
                    rows(&cols, a..(a + CHUNK_ROWS).min(h), bufs, sink);
                }
            };
            helper.run(
                &|s: &mut Scratch| work(&mut RowBufs::of(s, cw, S::FEATURES)),
                || work(&mut mine),
            );
        }
        _ => rows(&cols, 0..h, &mut mine, sink),
    }
    Ok(())
}

/// `g(y, x)`, the rows from (y, x) to the nearest background pixel of its
/// column, over the box (columns `cx0..cx1`, rows from `ry0`, `g.len() / cw`
/// of them), and the row of that pixel when `nearest_row` is not empty:
/// compiled twice, for the baseline CPU and for AVX2 (chosen at run time).
fn column_passes(mask: &Mask, bx: (usize, usize, usize), g: &mut [u16], nearest_row: &mut [u32]) {
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU has AVX2, checked just above.
        return unsafe { column_passes_avx2(mask, bx, g, nearest_row) };
    }
    column_passes_impl(mask, bx, g, nearest_row)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn column_passes_avx2(
    mask: &Mask,
    bx: (usize, usize, usize),
    g: &mut [u16],
    nearest_row: &mut [u32],
) {
    column_passes_impl(mask, bx, g, nearest_row)
}

/// Both passes run a whole row at a time, never down a strided column
/// (which aliases in the cache at power-of-two widths), and vectorise.
#[inline(always)]
fn column_passes_impl(
    mask: &Mask,
    (cx0, cx1, ry0): (usize, usize, usize),
    g: &mut [u16],
    nearest_row: &mut [u32],
) {
    let cw = cx1 - cx0;
    let rh = g.len() / cw;
    let row = |y: usize| &mask.row(y)[cx0..cx1];
    // Forward: rows above.
    for (gx, &m) in g[..cw].iter_mut().zip(row(ry0)) {
        *gx = if m != 0 { G_INF } else { 0 };
    }
    for ly in 1..rh {
        let (above, cur) = g[(ly - 1) * cw..(ly + 1) * cw].split_at_mut(cw);
        for ((gx, &up), &m) in cur.iter_mut().zip(above.iter()).zip(row(ry0 + ly)) {
            // Branch-free, so that the pass vectorises.
            *gx = up.saturating_add(1) & ((m != 0) as u16).wrapping_neg();
        }
    }
    if nearest_row.is_empty() {
        // Backward: rows below.
        for ly in (0..rh - 1).rev() {
            let (cur, below) = g[ly * cw..(ly + 2) * cw].split_at_mut(cw);
            for (c, &b) in cur.iter_mut().zip(below.iter()) {
                *c = (*c).min(b.saturating_add(1));
            }
        }
        return;
    }
    for ly in 0..rh {
        let r = row(ry0 + ly);
        for x in 0..cw {
            nearest_row[ly * cw + x] = if r[x] == 0 {
                (ry0 + ly) as u32
            } else if ly > 0 {
                nearest_row[(ly - 1) * cw + x]
            } else {
                0
            };
        }
    }
    for ly in (0..rh - 1).rev() {
        let (cur, below) = g[ly * cw..(ly + 2) * cw].split_at_mut(cw);
        let (nr, nr_below) = nearest_row[ly * cw..(ly + 2) * cw].split_at_mut(cw);
        for x in 0..cw {
            let from_below = below[x].saturating_add(1);
            if from_below < cur[x] {
                (cur[x], nr[x]) = (from_below, nr_below[x]);
            }
        }
    }
}

/// The row pass over rows `ys`, which only this thread writes: compiled
/// three times, for the baseline CPU, for AVX2 and for AVX-512 (chosen at
/// run time), since the window is vector code. With AVX-512 the
/// brute force runs 32 columns an instruction in 16-bit lanes and 16 in
/// f32 lanes, twice AVX2's: on this project's AMD EPYC VM the transform
/// takes half the time on every dense and real mask of the corpus.
fn rows<S: Sink>(cols: &Columns, ys: Range<usize>, bufs: &mut RowBufs, sink: &S) {
    #[cfg(test)]
    match LANES_FORCED.load(std::sync::atomic::Ordering::Relaxed) {
        LANES_NARROW => return rows_impl::<S, 16, 8>(cols, ys, bufs, sink),
        LANES_WIDE => return rows_impl::<S, 32, 16>(cols, ys, bufs, sink),
        _ => {}
    }
    #[cfg(target_arch = "x86_64")]
    {
        if std::is_x86_feature_detected!("avx512f") && std::is_x86_feature_detected!("avx512bw") {
            // SAFETY: the CPU has AVX-512F and BW (which imply AVX2),
            // checked just above.
            return unsafe { rows_avx512(cols, ys, bufs, sink) };
        }
        if std::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU has AVX2, checked just above.
            return unsafe { rows_avx2(cols, ys, bufs, sink) };
        }
    }
    rows_impl::<S, 16, 8>(cols, ys, bufs, sink)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn rows_avx2<S: Sink>(cols: &Columns, ys: Range<usize>, bufs: &mut RowBufs, sink: &S) {
    rows_impl::<S, 16, 8>(cols, ys, bufs, sink)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,avx512f,avx512bw")]
fn rows_avx512<S: Sink>(cols: &Columns, ys: Range<usize>, bufs: &mut RowBufs, sink: &S) {
    rows_impl::<S, 32, 16>(cols, ys, bufs, sink)
}

/// Tests only: which row pass `rows` takes. `LANES_CPU`, the CPU's
/// (the default); `LANES_NARROW` and `LANES_WIDE`, the 16/8 and 32/16
/// lanes built for the baseline CPU, so that both are tested whatever the
/// CPU.
#[cfg(test)]
pub(crate) static LANES_FORCED: std::sync::atomic::AtomicU8 =
    std::sync::atomic::AtomicU8::new(LANES_CPU);
#[cfg(test)]
pub(crate) const LANES_CPU: u8 = 0;
#[cfg(test)]
pub(crate) const LANES_NARROW: u8 = 1;
#[cfg(test)]
pub(crate) const LANES_WIDE: u8 = 2;

/// The row pass with the brute force in `L16` 16-bit lanes and `L` f32
/// lanes (at most [`LANES16`], and `L16` a multiple of `L`).
#[inline(always)]
fn rows_impl<S: Sink, const L16: usize, const L: usize>(
    cols: &Columns,
    ys: Range<usize>,
    b: &mut RowBufs,
    sink: &S,
) {
    let &Columns {
        mask,
        g,
        nearest_row,
        cx0,
        cx1,
        ry0,
        ry1,
        sr2,
        sc2,
        unit,
    } = cols;
    let (w, cw) = (mask.width(), cx1 - cx0);
    for y in ys {
        if y < ry0 || y >= ry1 {
            sink.background(y, 0, w);
            continue;
        }
        let ly = y - ry0;
        let gc = &g[ly * cw..(ly + 1) * cw];
        let nr = if S::FEATURES {
            &nearest_row[ly * cw..(ly + 1) * cw]
        } else {
            &[]
        };
        let row = &mask.row(y)[cx0..cx1];
        let todo = if !S::FEATURES && unit {
            // The whole row at once, as if every pixel were within
            // `MAX_WINDOW` columns of its nearest background pixel; the
            // runs where a pixel is not are redone below, one at a time.
            // It writes the box's columns, background included: only the
            // columns outside are written as background.
            sink.background(y, 0, cx0);
            sink.background(y, cx1, w);
            sink.run_f32(
                y,
                cx0,
                speculate::<L16, L>(gc, b.window16, b.window, b.speculated),
            );
            Todo::Unsettled(Unsettled::new(row, b.speculated))
        } else {
            sink.background(y, 0, w);
            Todo::All(runs(row))
        };
        for (a, e) in todo {
            run_envelope(gc, a, e, sr2, sc2, b.d2, b.arg, b.f, b.v, b.z);
            if S::FEATURES {
                for x in a..e {
                    b.feats[x] = if b.d2[x].is_finite() {
                        nr[b.arg[x]] * w as u32 + (cx0 + b.arg[x]) as u32
                    } else {
                        NO_FEATURE
                    };
                }
            }
            let fs: &[u32] = if S::FEATURES { &b.feats[a..e] } else { &[] };
            sink.run(y, cx0 + a, &b.d2[a..e], fs);
        }
    }
}

/// Unit spacing: `D²(x) = min over |δ| of g(x + δ)² + δ²` over the whole
/// row, by brute force, with no regard to runs (on textured masks a row
/// holds hundreds of short ones, and their overheads dominate). A vector of
/// columns is done once every lane's minimum is at most `(δ + 1)²`, since
/// every column further out adds at least that much: a pixel costs about
/// its distance, background nothing.
///
/// First in 16-bit lanes, `L16` columns at a time (twice the columns
/// of f32 lanes per instruction), for every pixel within [`MAX16`] of its
/// nearest background pixel: squares saturate at `u16::MAX`, which is above
/// every minimum a lane is settled with (at most `(MAX16 + 1)²`), so a
/// saturated candidate never wins and a settled minimum is exact. Vectors
/// with a lane left are done again in f32 lanes ([`brute_f32`]), up to
/// [`MAX_WINDOW`]; lanes not done by then (wide limbs, columns without
/// background) are left +inf, for [`Unsettled`] to find and the envelope
/// to redo. Writes `out[..w]` and returns it; `window16` and `window` hold
/// the candidates.
#[inline(always)]
fn speculate<'o, const L16: usize, const L: usize>(
    g: &[u16],
    window16: &mut [u16],
    window: &mut [f32],
    out: &'o mut [f32],
) -> &'o [f32] {
    let w = g.len();
    let (row16, _) = window16.split_at_mut(PAD16 + w + PAD16);
    row16[..PAD16].fill(u16::MAX);
    row16[PAD16 + w..].fill(u16::MAX);
    for (o, &gx) in row16[PAD16..PAD16 + w].iter_mut().zip(g) {
        *o = (gx as u32 * gx as u32).min(u16::MAX as u32) as u16;
    }
    let row16: &[u16] = row16;
    let n = w.div_ceil(L16) * L16;
    let mut row32 = false;
    for (c, o) in out[..n].chunks_exact_mut(L16).enumerate() {
        let base = PAD16 + c * L16;
        let (m, settled) = brute_u16::<L16>(row16, base);
        for (o, &m) in o.iter_mut().zip(&m) {
            *o = m as f32;
        }
        if settled {
            continue;
        }
        // A lane further than MAX16: both halves again in f32, from the
        // candidate row built once for the row.
        if !row32 {
            let row = &mut window[..WINDOW_PAD + w + WINDOW_PAD];
            row[..WINDOW_PAD].fill(f32::INFINITY);
            row[WINDOW_PAD + w..].fill(f32::INFINITY);
            for (o, &gx) in row[WINDOW_PAD..WINDOW_PAD + w].iter_mut().zip(g) {
                *o = gx as f32 * gx as f32;
            }
            row32 = true;
        }
        let row: &[f32] = window;
        for (h, o) in o.chunks_exact_mut(L).enumerate() {
            o.copy_from_slice(&brute_f32::<L>(row, WINDOW_PAD + c * L16 + h * L));
        }
    }
    &out[..w]
}

/// [`speculate`]'s 16-bit pass over the `L16` columns from `base` of
/// the padded candidate row: the minima, and whether every lane is settled
/// (within [`MAX16`]).
#[inline(always)]
fn brute_u16<const L16: usize>(row: &[u16], base: usize) -> ([u16; L16], bool) {
    let mut m = [0u16; L16];
    m.copy_from_slice(&row[base..base + L16]);
    // The first shift alone: on noise, most pixels are done by it.
    if m.iter().fold(false, |any, &v| any | (v > 1)) {
        let (l, r) = (
            &row[base - 1..base - 1 + L16],
            &row[base + 1..base + 1 + L16],
        );
        for i in 0..L16 {
            m[i] = m[i].min(l[i].min(r[i]).saturating_add(1));
        }
    }
    let (mut delta, mut settled) = (1usize, true);
    loop {
        let next = ((delta + 1) * (delta + 1)) as u16;
        if m.iter().fold(true, |all, &v| all & (v <= next)) {
            break;
        }
        if delta + 4 > MAX16 {
            settled = false;
            break;
        }
        // Four shifts at a time between tests (the minimum's dependency
        // chain and the exit test are paid once for the four).
        let mut c = [u16::MAX; L16];
        for k in 1..=4 {
            let d = delta + k;
            let dd = (d * d) as u16;
            // SAFETY: base - d >= PAD16 - MAX16 > 0, and base + d + L16
            // <= PAD16 + n + MAX16, within the row's PAD16 + w + PAD16
            // (n < w + L16 <= w + LANES16).
            let (l, r) = unsafe {
                (
                    row.get_unchecked(base - d..base - d + L16),
                    row.get_unchecked(base + d..base + d + L16),
                )
            };
            for i in 0..L16 {
                let lr = l[i].min(r[i]).saturating_add(dd);
                c[i] = c[i].min(lr);
            }
        }
        for i in 0..L16 {
            m[i] = m[i].min(c[i]);
        }
        delta += 4;
    }
    (m, settled)
}

/// [`speculate`]'s f32 pass over the `L` columns from `base` of the
/// padded f32 candidate row, up to [`MAX_WINDOW`]; lanes not settled by
/// then are +inf.
#[inline(always)]
fn brute_f32<const L: usize>(row: &[f32], base: usize) -> [f32; L] {
    let mut m = [0f32; L];
    m.copy_from_slice(&row[base..base + L]);
    let (mut delta, mut df) = (0, 0f32);
    loop {
        let next = (df + 1.0) * (df + 1.0);
        if m.iter().fold(true, |all, &v| all & (v <= next)) {
            break;
        }
        if delta + 4 > MAX_WINDOW {
            for v in &mut m {
                if *v > next {
                    *v = f32::INFINITY;
                }
            }
            break;
        }
        let mut c = [f32::INFINITY; L];
        for k in 1..=4 {
            let d = delta + k;
            let dd = (df + k as f32) * (df + k as f32);
            // SAFETY: base - d >= WINDOW_PAD - MAX_WINDOW > 0, and base + d
            // + L <= WINDOW_PAD + n + MAX_WINDOW, below the row's
            // WINDOW_PAD + w + WINDOW_PAD (n < w + LANES16, WINDOW_PAD =
            // MAX_WINDOW + LANES16).
            let (l, r) = unsafe {
                (
                    row.get_unchecked(base - d..base - d + L),
                    row.get_unchecked(base + d..base + d + L),
                )
            };
            for i in 0..L {
                let lr = if l[i] < r[i] { l[i] } else { r[i] } + dd;
                c[i] = if lr < c[i] { lr } else { c[i] };
            }
        }
        for i in 0..L {
            m[i] = if c[i] < m[i] { c[i] } else { m[i] };
        }
        (delta, df) = (delta + 4, df + 4.0);
    }
    m
}

/// The runs of a row that hold a pixel [`speculate`] could not settle.
struct Unsettled<'a> {
    mask: &'a [u8],
    speculated: &'a [f32],
    x: usize,
}

impl<'a> Unsettled<'a> {
    fn new(mask: &'a [u8], speculated: &'a [f32]) -> Self {
        Self {
            mask,
            speculated: &speculated[..mask.len()],
            x: 0,
        }
    }
}

impl Iterator for Unsettled<'_> {
    type Item = (usize, usize);
    #[inline(always)]
    fn next(&mut self) -> Option<(usize, usize)> {
        let (s, w) = (self.speculated, self.mask.len());
        let mut x = self.x;
        // A vector at a time: most of a textured row is settled.
        while x + LANES <= w
            && s[x..x + LANES]
                .iter()
                .fold(true, |all, &v| all & (v < f32::INFINITY))
        {
            x += LANES;
        }
        while x < w && s[x] < f32::INFINITY {
            x += 1;
        }
        if x == w {
            self.x = w;
            return None;
        }
        // An unsettled pixel is foreground (background is 0): its run.
        let mut a = x;
        while a > 0 && self.mask[a - 1] != 0 {
            a -= 1;
        }
        while x < w && self.mask[x] != 0 {
            x += 1;
        }
        self.x = x;
        Some((a, x))
    }
}

/// The runs a row's pass works on: all of them, or the unsettled ones.
enum Todo<'a> {
    All(crate::runs::Runs<'a>),
    Unsettled(Unsettled<'a>),
}

impl Iterator for Todo<'_> {
    type Item = (usize, usize);
    #[inline(always)]
    fn next(&mut self) -> Option<(usize, usize)> {
        match self {
            Todo::All(r) => r.next(),
            Todo::Unsettled(r) => r.next(),
        }
    }
}

/// The furthest shift [`speculate`] tries (a multiple of 4); pixels
/// further from background than that go to the envelope.
const MAX_WINDOW: usize = 512;

/// The furthest shift of [`speculate`]'s 16-bit pass (1 plus a multiple of
/// 4): `(MAX16 + 1)²` must be below `u16::MAX`.
const MAX16: usize = 253;
/// The most lanes of the 16-bit pass (u16 lanes of AVX-512; AVX2 has 16):
/// the margins are sized for it.
const LANES16: usize = 32;
/// Margin of the 16-bit candidate row on each side.
const PAD16: usize = MAX16 + LANES16;

/// Margin of [`speculate`]'s candidate row on each side: the furthest shift
/// plus the widest 16-bit vector (the f32 pass works on the columns of a
/// 16-bit vector, up to [`LANES16`] − 1 past the row's end).
const WINDOW_PAD: usize = MAX_WINDOW + LANES16;
/// The vector width [`Unsettled`] scans by (f32 lanes of AVX2).
const LANES: usize = 8;

/// Length of the scratch [`speculate`] needs for rows of `w` columns: the
/// padded candidate row, then the results.
fn window_len(w: usize) -> usize {
    (WINDOW_PAD + w + WINDOW_PAD) + (w + LANES16)
}

/// Length of the 16-bit candidate row for rows of `w` columns.
fn window16_len(w: usize) -> usize {
    PAD16 + w + PAD16
}

/// The lower envelope of the parabolas over the foreground run `a..b` and
/// its bounding background pixels; writes `d2[a..b]` and `arg[a..b]` (the
/// column of the winning parabola).
///
/// Crossings are kept as fractions `[numerator, denominator]`, with a
/// positive denominator, and compared by cross-multiplication: no division
/// on the envelope's critical path.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn run_envelope(
    g: &[u16],
    a: usize,
    b: usize,
    sr2: f64,
    sc2: f64,
    d2: &mut [f64],
    arg: &mut [usize],
    f: &mut [f64],
    v: &mut [usize],
    z: &mut [[f64; 2]],
) {
    const NEG_INF: [f64; 2] = [f64::NEG_INFINITY, 1.0];
    const POS_INF: [f64; 2] = [f64::INFINITY, 1.0];
    let w = g.len();
    let lo = a.saturating_sub(1);
    let hi = b.min(w - 1); // b is exclusive: the bounding background pixel
    // Every pixel of the run is within `reach` columns of a bounding
    // background pixel, so D² <= sc2 reach² on the whole run, and a parabola
    // whose apex is at least that high never wins (at best it ties): skip it.
    // Inside a wide limb most columns reach background far above or below,
    // and this leaves few parabolas.
    let reach = match (a > 0, b < w) {
        (true, true) => (b - a).div_ceil(2),
        (true, false) | (false, true) => b - a,
        (false, false) => usize::MAX,
    };
    let ceiling = if reach == usize::MAX {
        f64::INFINITY
    } else {
        sc2 * (reach * reach) as f64
    };
    let mut k = usize::MAX; // index of the top parabola; MAX = none yet
    for q in lo..=hi {
        let gq = g[q];
        // The parabola's apex: f(q).
        let fq = sr2 * (gq as f64) * (gq as f64);
        if gq == G_INF || fq >= ceiling {
            continue;
        }
        let qf = q as f64;
        f[q] = fq;
        if k == usize::MAX {
            k = 0;
            v[0] = q;
            z[0] = NEG_INF;
            z[1] = POS_INF;
            continue;
        }
        let hq = fq + sc2 * qf * qf;
        // z[0] = -inf, so the envelope never pops its first parabola.
        let s = loop {
            let p = v[k];
            let pf = p as f64;
            let s = [hq - (f[p] + sc2 * pf * pf), 2.0 * sc2 * (qf - pf)];
            if s[0] * z[k][1] <= z[k][0] * s[1] {
                k -= 1;
            } else {
                break s;
            }
        };
        k += 1;
        v[k] = q;
        z[k] = s;
        z[k + 1] = POS_INF;
    }
    if k == usize::MAX {
        d2[a..b].fill(f64::INFINITY);
        arg[a..b].fill(0);
        return;
    }
    // Parabola j holds from where j - 1 gives way up to (excluding) the first
    // column x with z[j + 1] < x: filled a segment at a time, in loops that
    // vectorise.
    let mut x = a;
    for j in 0..=k {
        if x >= b {
            break;
        }
        let [num, den] = z[j + 1];
        let beyond = |c: usize| num < c as f64 * den;
        let end = if num == f64::INFINITY {
            b
        } else {
            // A guess by division, then made exact by the comparison itself.
            let mut e = ((num / den).floor() + 1.0).clamp(x as f64, b as f64) as usize;
            while e > x && beyond(e - 1) {
                e -= 1;
            }
            while e < b && !beyond(e) {
                e += 1;
            }
            e
        };
        let (p, fp) = (v[j], f[v[j]]);
        for (xi, o) in d2[x..end].iter_mut().enumerate() {
            let dx = (x + xi) as f64 - p as f64;
            *o = sc2 * dx * dx + fp;
        }
        arg[x..end].fill(p);
        x = end;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hand_worked_squared_distances() {
        #[rustfmt::skip]
        let px = [
            0, 1, 1, 1, 1,
            1, 1, 1, 1, 1,
            1, 1, 1, 1, 0,
        ];
        let m = Mask::packed(&px, 5, 3).unwrap();
        let mut s = Scratch::new();
        let mut out = [0u32; 15];
        squared(&m, &mut out, &mut s).unwrap();
        #[rustfmt::skip]
        assert_eq!(out, [
            0, 1, 4, 5, 4,
            1, 2, 5, 2, 1,
            4, 5, 4, 1, 0,
        ]);
        let mut d = [0f32; 15];
        let mut feat = [0u32; 15];
        distance_with_features(
            &m,
            Spacing { row: 3.0, col: 1.0 },
            &mut d,
            &mut feat,
            &mut s,
        )
        .unwrap();
        // Rows 3 apart: (1, 0) is 3 from (0, 0) and sqrt(9 + 16) = 5 from (2, 4).
        assert_eq!(d[5], 3.0);
        assert_eq!(feat[5], 0);
        assert_eq!(feat[9], 14);
        assert_eq!(d[9], 3.0);
    }

    /// The baseline path (16 and 8 lanes), the 32 and 16 lanes of the
    /// AVX-512 path built for the baseline CPU (so that the wide code is
    /// tested on any CPU), and this CPU's own, each against the brute
    /// force, on rows wide enough for all three passes: sparse background
    /// leaves pixels beyond MAX16 and MAX_WINDOW. Seen failing with the
    /// 16-bit pass's four shifts at a time cut to three, and with the f32
    /// pass's vectors taken 8 columns apart (wrong for the wide lanes
    /// alone) and 16 apart (for the narrow lanes alone).
    #[test]
    fn both_lane_widths_are_exact() {
        let mut rng = 0x9e37_79b9_7f4a_7c15u64;
        let mut next = move || {
            rng ^= rng << 13;
            rng ^= rng >> 7;
            rng ^= rng << 17;
            rng
        };
        let mut passes = [false; 3];
        for case in 0..40 {
            let (w, h) = (33 + (next() % 1200) as usize, 1 + (next() % 10) as usize);
            // Background one pixel in 4 up to one in 4000.
            let every = [4u64, 40, 400, 4000][case % 4];
            let px: Vec<u8> = (0..w * h).map(|_| (next() % every != 0) as u8).collect();
            let m = Mask::packed(&px, w, h).unwrap();
            let want = crate::brute::euclidean_squared(&m, Spacing::UNIT);
            for (k, (lo, hi)) in [
                (0, MAX16),
                (MAX16, MAX_WINDOW),
                (MAX_WINDOW, usize::MAX / 4),
            ]
            .into_iter()
            .enumerate()
            {
                passes[k] |= want
                    .iter()
                    .any(|&d| d.is_finite() && d > (lo * lo) as f64 && d <= (hi as f64).powi(2));
            }
            for lanes in [LANES_CPU, LANES_NARROW, LANES_WIDE] {
                LANES_FORCED.store(lanes, std::sync::atomic::Ordering::Relaxed);
                let mut out = vec![7u32; w * h];
                squared(&m, &mut out, &mut Scratch::new()).unwrap();
                LANES_FORCED.store(LANES_CPU, std::sync::atomic::Ordering::Relaxed);
                for (i, (&o, &d)) in out.iter().zip(&want).enumerate() {
                    let d = if d.is_finite() { d as u32 } else { UNREACHABLE };
                    assert_eq!(o, d, "{w}x{h}, lanes {lanes}: pixel ({}, {})", i % w, i / w);
                }
            }
        }
        assert_eq!(passes, [true; 3], "every pass met");
    }

    /// Pixels further from background than [`speculate`] reaches (and
    /// columns without background) are the envelope's: a wide strip with
    /// a few background pixels, against the brute force.
    #[test]
    fn far_pixels_are_exact() {
        let (w, h) = (2 * MAX_WINDOW + 100, 60);
        let mut px = vec![1u8; w * h];
        for (x, y) in [(5, 30), (9, 59), (w - 1, 0)] {
            px[y * w + x] = 0;
        }
        let m = Mask::packed(&px, w, h).unwrap();
        let mut out = vec![7u32; w * h];
        squared(&m, &mut out, &mut Scratch::new()).unwrap();
        let want = crate::brute::euclidean_squared(&m, Spacing::UNIT);
        // Every pass is met: 16-bit lanes, f32 lanes, the envelope.
        let band = |lo: usize, hi: usize| {
            want.iter()
                .any(|&d| d > (lo * lo) as f64 && d <= (hi * hi) as f64)
        };
        assert!(band(1, MAX16) && band(MAX16 + 1, MAX_WINDOW));
        assert!(want.iter().any(|&d| d > (MAX_WINDOW * MAX_WINDOW) as f64));
        for (i, (&o, &d)) in out.iter().zip(&want).enumerate() {
            assert_eq!(o as f64, d, "pixel ({}, {})", i % w, i / w);
        }
    }
}
