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
//! The backward column pass of row y is fused with the row pass of row y,
//! into a row buffer, so the column buffer (u16) is written once and read
//! once. Runs of short reach (unit spacing) take a vectorised brute force
//! over a window that provably holds the answer ([`MAX_WINDOW`]); the others
//! take the envelope.
//!
//! For unit spacing every squared distance is an integer computed exactly in
//! f64 (a parabola crossing is only used to choose between two candidates
//! whose values at the integer column are then computed exactly, and two
//! candidates can only be confused when they tie), so [`squared`] returns the
//! exact integer squared distances.

use crate::runs::for_each_run;
use crate::{DistMapError, Mask, Scratch, Spacing, check_output, ensure};

/// `g` of a column without any background pixel (so images are limited to
/// 65 534 rows and columns).
const G_INF: u16 = u16::MAX;
/// Feature value of a pixel that has no nearest background pixel.
pub const NO_FEATURE: u32 = u32::MAX;
/// Squared distance of a pixel that has no nearest background pixel.
pub const UNREACHABLE: u32 = u32::MAX;

/// Exact Euclidean distance with pixel spacing.
pub fn distance(
    mask: &Mask,
    spacing: Spacing,
    out: &mut [f32],
    scratch: &mut Scratch,
) -> Result<(), DistMapError> {
    check_output(mask, out.len())?;
    let w = mask.width();
    // sqrt in f32 of an exact f32 equals sqrt in f64 rounded to f32: a
    // double rounding from 53 bits is innocuous for sqrt (53 >= 2*24 + 2).
    let mut sink = ValueSink {
        out,
        w,
        from_f64: |v: f64| v.sqrt() as f32,
        from_f32: f32::sqrt,
    };
    transform(mask, spacing, scratch, &mut sink)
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
    let mut sink = ValueSink {
        out,
        w,
        from_f64,
        from_f32: |v: f32| v as u32,
    };
    transform(mask, Spacing::UNIT, scratch, &mut sink)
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
    let mut sink = ValueSink {
        out,
        w,
        from_f64: |v: f64| v,
        from_f32: |v: f32| v as f64,
    };
    transform(mask, spacing, scratch, &mut sink)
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
    transform(
        mask,
        spacing,
        scratch,
        &mut FeatureSink { out, features, w },
    )
}

/// Where the results go. Background pixels are written by `background_row`;
/// each foreground run of row y by `run(y, a, b, d², features)`, with
/// `d²[a..b]` (and `features[a..b]` when `FEATURES`).
trait Sink {
    const FEATURES: bool;
    fn background_row(&mut self, y: usize);
    fn run(&mut self, y: usize, a: usize, b: usize, d2: &[f64], features: &[u32]);
    /// A run whose squared distances are integers held exactly in f32.
    fn run_f32(&mut self, y: usize, a: usize, b: usize, d2: &[f32]);
}

/// One value per pixel, converted from the squared distance: `from_f64`
/// for the envelope's results, `from_f32` for the window's (exact integers).
struct ValueSink<'a, T, F, G> {
    out: &'a mut [T],
    w: usize,
    from_f64: F,
    from_f32: G,
}

impl<T, F, G> Sink for ValueSink<'_, T, F, G>
where
    T: Copy + Default,
    F: Fn(f64) -> T,
    G: Fn(f32) -> T,
{
    const FEATURES: bool = false;
    fn background_row(&mut self, y: usize) {
        self.out[y * self.w..][..self.w].fill(T::default());
    }
    #[inline]
    fn run(&mut self, y: usize, a: usize, b: usize, d2: &[f64], _: &[u32]) {
        let row = &mut self.out[y * self.w + a..y * self.w + b];
        for (o, &v) in row.iter_mut().zip(&d2[a..b]) {
            *o = (self.from_f64)(v);
        }
    }
    #[inline]
    fn run_f32(&mut self, y: usize, a: usize, b: usize, d2: &[f32]) {
        let row = &mut self.out[y * self.w + a..y * self.w + b];
        for (o, &v) in row.iter_mut().zip(&d2[a..b]) {
            *o = (self.from_f32)(v);
        }
    }
}

struct FeatureSink<'a> {
    out: &'a mut [f32],
    features: &'a mut [u32],
    w: usize,
}
impl Sink for FeatureSink<'_> {
    const FEATURES: bool = true;
    fn run_f32(&mut self, _: usize, _: usize, _: usize, _: &[f32]) {
        unreachable!("features always take the envelope, which knows the nearest column")
    }
    fn background_row(&mut self, y: usize) {
        let w = self.w;
        self.out[y * w..][..w].fill(0.0);
        for (x, f) in self.features[y * w..][..w].iter_mut().enumerate() {
            *f = (y * w + x) as u32;
        }
    }
    fn run(&mut self, y: usize, a: usize, b: usize, d2: &[f64], features: &[u32]) {
        let w = self.w;
        for (o, &v) in self.out[y * w + a..y * w + b].iter_mut().zip(&d2[a..b]) {
            *o = v.sqrt() as f32;
        }
        self.features[y * w + a..y * w + b].copy_from_slice(&features[a..b]);
    }
}

/// Runs the transform, handing the results to `sink` row by row.
fn transform<S: Sink>(
    mask: &Mask,
    spacing: Spacing,
    scratch: &mut Scratch,
    sink: &mut S,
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
    let g = ensure(u16_a, w * h, 0);
    let rows = ensure(u16_b, 2 * w, 0);
    let (mut g_cur, mut g_below) = rows.split_at_mut(w);
    let nearest_row = ensure(u32_b, if S::FEATURES { w * h } else { 0 }, 0);
    let nr_rows = ensure(u32_c, if S::FEATURES { 3 * w } else { 0 }, 0);
    let (feats, nr_rows) = nr_rows.split_at_mut(if S::FEATURES { w } else { 0 });
    let (mut nr_cur, mut nr_below) = nr_rows.split_at_mut(if S::FEATURES { w } else { 0 });
    let fd = ensure(f64_b, 2 * w, 0.0);
    let (f, d2) = fd.split_at_mut(w);
    let z = ensure(f64x2, w + 1, [0.0, 1.0]);
    let v = ensure(usize_a, w, 0);
    let arg = ensure(usize_b, w, 0);
    let window = ensure(f32_a, 2 * w, 0.0);

    // Forward column pass: rows above.
    for (gx, &m) in g[..w].iter_mut().zip(mask.row(0)) {
        *gx = if m != 0 { G_INF } else { 0 };
    }
    for y in 1..h {
        let (above, cur) = g[(y - 1) * w..(y + 1) * w].split_at_mut(w);
        for ((gx, &up), &m) in cur.iter_mut().zip(above.iter()).zip(mask.row(y)) {
            // Branch-free, so that the pass vectorises.
            *gx = up.saturating_add(1) & ((m != 0) as u16).wrapping_neg();
        }
    }
    if S::FEATURES {
        for y in 0..h {
            let row = mask.row(y);
            for x in 0..w {
                nearest_row[y * w + x] = if row[x] == 0 {
                    y as u32
                } else if y > 0 {
                    nearest_row[(y - 1) * w + x]
                } else {
                    0
                };
            }
        }
    }

    let sr2 = spacing.row * spacing.row;
    let sc2 = spacing.col * spacing.col;
    let unit = spacing.is_unit();
    g_below.fill(G_INF);
    for y in (0..h).rev() {
        // Backward column pass for row y, into a row buffer: the big buffer
        // is read once and never written back.
        let g_row = &g[y * w..(y + 1) * w];
        if S::FEATURES {
            let nr = &nearest_row[y * w..(y + 1) * w];
            for x in 0..w {
                let from_below = g_below[x].saturating_add(1);
                (g_cur[x], nr_cur[x]) = if from_below < g_row[x] {
                    (from_below, nr_below[x])
                } else {
                    (g_row[x], nr[x])
                };
            }
        } else {
            for ((c, &gy), &b) in g_cur.iter_mut().zip(g_row).zip(g_below.iter()) {
                *c = gy.min(b.saturating_add(1));
            }
        }
        sink.background_row(y);
        let gc: &[u16] = g_cur;
        for_each_run(mask.row(y), |a, b| {
            if !S::FEATURES && unit && run_window(gc, a, b, window) {
                sink.run_f32(y, a, b, &window[w..]);
                return;
            }
            run_envelope(gc, a, b, sr2, sc2, d2, arg, f, v, z);
            if S::FEATURES {
                for x in a..b {
                    feats[x] = if d2[x].is_finite() {
                        nr_cur[arg[x]] * w as u32 + arg[x] as u32
                    } else {
                        NO_FEATURE
                    };
                }
            }
            sink.run(y, a, b, d2, feats);
        });
        std::mem::swap(&mut g_cur, &mut g_below);
        std::mem::swap(&mut nr_cur, &mut nr_below);
    }
    Ok(())
}

/// The widest window [`run_window`] takes on; past it the envelope is faster.
const MAX_WINDOW: usize = 16;

/// Unit spacing, short reach: `D²(x) = min over |δ| <= R of g(x + δ)² + δ²`
/// by brute force over a window, vectorised across the run (f32 lanes).
///
/// R is the largest, over the run, of `min(g(x), h(x))` where h(x) is the
/// distance to the run's bounding background pixels: D(x) is at most both,
/// so no column further than R can win. Exact: every candidate is an integer,
/// those below 2²⁴ are exact in f32, and rounding, being monotonic, keeps the
/// larger ones above them. Returns false (and does nothing) when R exceeds
/// [`MAX_WINDOW`] or the run has no bound; otherwise the squared distances
/// are in `window[w + a..w + b]`.
#[inline]
fn run_window(g: &[u16], a: usize, b: usize, window: &mut [f32]) -> bool {
    let w = g.len();
    let (lo, hi) = (a.saturating_sub(1), b.min(w - 1));
    // Distance to the bounding background pixels, "far" where there is none.
    let far = if a > 0 { 0 } else { usize::MAX / 2 };
    let far_right = if b < w { 0 } else { usize::MAX / 2 };
    let reach = g[a..b]
        .iter()
        .enumerate()
        .map(|(i, &gx)| (gx as usize).min(i + 1 + far).min(b - a - i + far_right))
        .max()
        .unwrap_or(0);
    if reach > MAX_WINDOW {
        return false;
    }
    let (g2, acc) = window.split_at_mut(w);
    for (o, &gx) in g2[lo..=hi].iter_mut().zip(&g[lo..=hi]) {
        // G_INF (65535) is a column without background: its square, 4.3e9,
        // is beyond any window (at most 2 * 16²) and never wins.
        *o = gx as f32 * gx as f32;
    }
    let acc = &mut acc[a..b];
    acc.copy_from_slice(&g2[a..b]);
    for delta in 1..=reach {
        let dd = (delta * delta) as f32;
        // Candidates to the left, x - delta >= lo.
        let first = (lo + delta).max(a);
        if first < b {
            for (o, &c) in acc[first - a..]
                .iter_mut()
                .zip(&g2[first - delta..b - delta])
            {
                *o = o.min(c + dd);
            }
        }
        // Candidates to the right, x + delta <= hi.
        let last = (hi + 1).saturating_sub(delta).min(b);
        if last > a {
            for (o, &c) in acc[..last - a].iter_mut().zip(&g2[a + delta..last + delta]) {
                *o = o.min(c + dd);
            }
        }
    }
    true
}

/// The lower envelope of the parabolas over the foreground run `a..b` and
/// its bounding background pixels; writes `d2[a..b]` and `arg[a..b]` (the
/// column of the winning parabola).
///
/// Crossings are kept as fractions `[numerator, denominator]`, with a
/// positive denominator, and compared by cross-multiplication: no division
/// on the envelope's critical path.
#[allow(clippy::too_many_arguments)]
#[inline]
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
    let mut k = usize::MAX; // index of the top parabola; MAX = none yet
    for q in lo..=hi {
        let gq = g[q];
        if gq == G_INF {
            continue;
        }
        let qf = q as f64;
        // The parabola's height at the origin: f(q) + sc2 q².
        let fq = sr2 * (gq as f64) * (gq as f64);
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
    let mut j = 0;
    for xi in a..b {
        let xf = xi as f64;
        while z[j + 1][0] < xf * z[j + 1][1] {
            j += 1;
        }
        let p = v[j];
        let dx = xf - p as f64;
        d2[xi] = sc2 * dx * dx + f[p];
        arg[xi] = p;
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
}
