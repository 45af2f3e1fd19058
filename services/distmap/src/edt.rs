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
//! The backward column pass of row y is fused with the row pass of row y, so
//! each row is touched while it is in cache.
//!
//! For unit spacing every squared distance is an integer computed exactly in
//! f64 (a parabola crossing is only used to choose between two candidates
//! whose values at the integer column are then computed exactly, and two
//! candidates can only be confused when they tie), so [`squared`] returns the
//! exact integer squared distances.

use crate::{DistMapError, Mask, Scratch, Spacing, check_output, ensure};

/// `g` of a column without any background pixel.
const G_INF: u32 = 1 << 30;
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
    transform(mask, spacing, false, scratch, |y, d2, _| {
        for (o, &v) in out[y * w..][..w].iter_mut().zip(d2) {
            *o = v.sqrt() as f32;
        }
    })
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
    transform(mask, Spacing::UNIT, false, scratch, |y, d2, _| {
        for (o, &v) in out[y * w..][..w].iter_mut().zip(d2) {
            *o = if v.is_finite() { v as u32 } else { UNREACHABLE };
        }
    })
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
    transform(mask, spacing, false, scratch, |y, d2, _| {
        out[y * w..][..w].copy_from_slice(d2);
    })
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
    transform(mask, spacing, true, scratch, |y, d2, feat| {
        for (o, &v) in out[y * w..][..w].iter_mut().zip(d2) {
            *o = v.sqrt() as f32;
        }
        features[y * w..][..w].copy_from_slice(feat);
    })
}

/// Runs the transform and hands each finished row to `emit(y, d², features)`
/// (features only when `want_features`; otherwise an empty slice).
fn transform(
    mask: &Mask,
    spacing: Spacing,
    want_features: bool,
    scratch: &mut Scratch,
    mut emit: impl FnMut(usize, &[f64], &[u32]),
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
        u32_a,
        u32_b,
        u32_c,
        f64_a,
        f64_b,
        usize_a,
        usize_b,
        ..
    } = scratch;
    let g = ensure(u32_a, w * h, 0);
    let nearest_row = ensure(u32_b, if want_features { w * h } else { 0 }, 0);
    let z = ensure(f64_a, w + 1, 0.0);
    let fd = ensure(f64_b, 2 * w, 0.0);
    let (f, d2) = fd.split_at_mut(w);
    let v = ensure(usize_a, w, 0);
    let arg = ensure(usize_b, w, 0);

    // Forward column pass.
    for (gx, &m) in g[..w].iter_mut().zip(mask.row(0)) {
        *gx = if m != 0 { G_INF } else { 0 };
    }
    for y in 1..h {
        let (above, cur) = g[(y - 1) * w..(y + 1) * w].split_at_mut(w);
        for ((gx, &up), &m) in cur.iter_mut().zip(above.iter()).zip(mask.row(y)) {
            *gx = if m != 0 { (up + 1).min(G_INF) } else { 0 };
        }
    }
    if want_features {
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
    let feats = ensure(u32_c, if want_features { w } else { 0 }, 0);
    for y in (0..h).rev() {
        // Backward column pass for row y.
        if y + 1 < h {
            let (cur, below) = g[y * w..(y + 2) * w].split_at_mut(w);
            if want_features {
                let (nr_cur, nr_below) = nearest_row[y * w..(y + 2) * w].split_at_mut(w);
                for x in 0..w {
                    if below[x] + 1 < cur[x] {
                        cur[x] = below[x] + 1;
                        nr_cur[x] = nr_below[x];
                    }
                }
            } else {
                for (c, &b) in cur.iter_mut().zip(below.iter()) {
                    *c = (*c).min(b + 1);
                }
            }
        }
        let grow = &g[y * w..(y + 1) * w];
        row_pass(grow, sr2, sc2, d2, arg, f, v, z);
        if want_features {
            let nr = &nearest_row[y * w..(y + 1) * w];
            for x in 0..w {
                feats[x] = if d2[x].is_finite() {
                    nr[arg[x]] * w as u32 + arg[x] as u32
                } else {
                    NO_FEATURE
                };
            }
        }
        emit(y, d2, feats);
    }
    Ok(())
}

/// Lower envelope of the parabolas of one row, foreground run by run.
#[allow(clippy::too_many_arguments)]
#[inline]
fn row_pass(
    g: &[u32],
    sr2: f64,
    sc2: f64,
    d2: &mut [f64],
    arg: &mut [usize],
    f: &mut [f64],
    v: &mut [usize],
    z: &mut [f64],
) {
    let w = g.len();
    let mut x = 0;
    while x < w {
        if g[x] == 0 {
            d2[x] = 0.0;
            arg[x] = x;
            x += 1;
            continue;
        }
        let a = x;
        while x < w && g[x] != 0 {
            x += 1;
        }
        let b = x - 1;
        // The run's columns plus its bounding background pixels.
        let lo = a.saturating_sub(1);
        let hi = (b + 1).min(w - 1);
        let mut k = usize::MAX; // index of the top parabola; MAX = none yet
        for q in lo..=hi {
            let gq = g[q];
            if gq >= G_INF {
                continue;
            }
            let fq = sr2 * (gq as f64) * (gq as f64);
            f[q] = fq;
            if k == usize::MAX {
                k = 0;
                v[0] = q;
                z[0] = f64::NEG_INFINITY;
                z[1] = f64::INFINITY;
                continue;
            }
            let qf = q as f64;
            // z[0] = -inf, so the envelope never pops its first parabola.
            let s = loop {
                let p = v[k];
                let pf = p as f64;
                let s = ((fq + sc2 * qf * qf) - (f[p] + sc2 * pf * pf)) / (2.0 * sc2 * (qf - pf));
                if s <= z[k] {
                    k -= 1;
                } else {
                    break s;
                }
            };
            k += 1;
            v[k] = q;
            z[k] = s;
            z[k + 1] = f64::INFINITY;
        }
        if k == usize::MAX {
            d2[a..=b].fill(f64::INFINITY);
            arg[a..=b].fill(0);
            continue;
        }
        let mut j = 0;
        for xi in a..=b {
            let xf = xi as f64;
            while z[j + 1] < xf {
                j += 1;
            }
            let p = v[j];
            let dx = xf - p as f64;
            d2[xi] = sc2 * dx * dx + f[p];
            arg[xi] = p;
        }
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
