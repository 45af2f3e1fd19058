//! Danielsson's vector propagation (P.-E. Danielsson, "Euclidean distance
//! mapping", 1980), in its 8-neighbour sequential form (8SSEDT).
//!
//! Every pixel keeps the offset (dy, dx) to the nearest background pixel it
//! has heard of, compared by `(sp0·dy)² + (sp1·dx)²` with the pixel spacing
//! `sp = (row, col)`. Two passes, each of two sweeps: top to bottom (left to
//! right from the neighbours above and to the left, then right to left from
//! the right neighbour), and bottom to top (mirror image).
//!
//! The result is always the distance to a real background pixel, so it is
//! never below the exact distance; but a pixel only hears of the offsets its
//! neighbours kept, and the true nearest pixel can be lost on the way.
//! Measured against the exact EDT (`tests/properties.rs`,
//! `danielsson_error_statistics`, on sparse random backgrounds, the hard case):
//!
//! | spacing (row, col) | max error | pixels inexact |
//! |---|---|---|
//! | 1, 1 | 0.035 px | 1 in 800 000 |
//! | 1, 2.5 | 0.19 px | 12 in 725 000 |
//! | 3, 1 | 0.29 px | 65 in 750 000 |
//!
//! (errors in units of the smaller spacing). The tests hold it to
//! [`MAX_ERROR_PX`] on every mask they generate, and to at most 1 % of the
//! pixels inexact. This is an empirical bound, not a theorem: no bound holds
//! for every configuration of the original algorithm.

use crate::{DistMapError, Mask, Scratch, Spacing, check_output, ensure};

/// The error bound against the exact Euclidean distance that the tests hold
/// Danielsson to, in units of the smaller pixel spacing (the largest error
/// measured, 0.29, rounded up).
pub const MAX_ERROR_PX: f64 = 0.5;

const FAR: i32 = 1 << 20;

/// Approximate Euclidean distance with pixel spacing.
pub fn distance(
    mask: &Mask,
    spacing: Spacing,
    out: &mut [f32],
    scratch: &mut Scratch,
) -> Result<(), DistMapError> {
    check_output(mask, out.len())?;
    let spacing = Spacing::new(spacing.row, spacing.col)?;
    let (w, h) = (mask.width(), mask.height());
    if w == 0 || h == 0 {
        return Ok(());
    }
    if w >= FAR as usize / 2 || h >= FAR as usize / 2 {
        return Err(DistMapError::TooLarge {
            width: w,
            height: h,
            max: FAR as usize / 2 - 1,
        });
    }
    let Scratch { vec2, f64_a, .. } = scratch;
    let vecs = ensure(vec2, w * h, [0, 0]);
    let dist = ensure(f64_a, w * h, 0.0);
    let (sr, sc) = (spacing.row, spacing.col);
    let norm = |v: [i32; 2]| {
        let a = sr * v[0] as f64;
        let b = sc * v[1] as f64;
        a * a + b * b
    };
    for y in 0..h {
        for (x, &m) in mask.row(y).iter().enumerate() {
            let v = if m != 0 { [FAR, FAR] } else { [0, 0] };
            vecs[y * w + x] = v;
            dist[y * w + x] = norm(v);
        }
    }
    // Offers p the nearest background pixel of its neighbour p + (dy, dx).
    let mut relax = |p: usize, n: usize, dy: i32, dx: i32| {
        let c = [vecs[n][0] + dy, vecs[n][1] + dx];
        let d = norm(c);
        if d < dist[p] {
            dist[p] = d;
            vecs[p] = c;
        }
    };
    for y in 0..h {
        for x in 0..w {
            let p = y * w + x;
            if y > 0 {
                let up = p - w;
                if x > 0 {
                    relax(p, up - 1, -1, -1);
                }
                relax(p, up, -1, 0);
                if x + 1 < w {
                    relax(p, up + 1, -1, 1);
                }
            }
            if x > 0 {
                relax(p, p - 1, 0, -1);
            }
        }
        for x in (0..w.saturating_sub(1)).rev() {
            let p = y * w + x;
            relax(p, p + 1, 0, 1);
        }
    }
    for y in (0..h).rev() {
        for x in (0..w).rev() {
            let p = y * w + x;
            if y + 1 < h {
                let down = p + w;
                if x + 1 < w {
                    relax(p, down + 1, 1, 1);
                }
                relax(p, down, 1, 0);
                if x > 0 {
                    relax(p, down - 1, 1, -1);
                }
            }
            if x + 1 < w {
                relax(p, p + 1, 0, 1);
            }
        }
        for x in 1..w {
            let p = y * w + x;
            relax(p, p - 1, 0, -1);
        }
    }
    for ((o, v), d) in out.iter_mut().zip(vecs.iter()).zip(dist.iter()) {
        *o = if v[0] >= FAR / 2 {
            f32::INFINITY
        } else {
            d.sqrt() as f32
        };
    }
    Ok(())
}
