//! The city-block (L1) distance by separable passes, exact.
//!
//! `d(y, x) = min over background (y', x') of |y − y'| + |x − x'|`
//! `        = min over x' of |x − x'| + g(y, x')`, where `g(y, x')` is the
//! distance down or up column x' to its nearest background pixel. So:
//!
//! 1. Columns, whole rows at a time (they vectorise): forward
//!    `g(y) = fg ? g(y − 1) + 1 : 0`, then backward `g(y) = min(g(y),
//!    g(y + 1) + 1)`.
//! 2. Rows: the 1-D L1 transform of `g`, a forward scan `f(x) = min(g(x),
//!    f(x − 1) + 1)` and a backward one `f(x) = min(f(x), f(x + 1) + 1)`.
//!    On x86_64 each scan runs in 8-lane SSE2 blocks: a prefix minimum
//!    within the block in three shifted steps (`v = min(v, shift_k(v) +
//!    k)`, k = 1, 2, 4), then the carry of the block before (`carry +
//!    1..=8`); elsewhere, four rows are scanned together so that four
//!    independent chains fill the pipelines.
//!
//! Only the columns of the foreground's bounding box (and one background
//! column each side) are scanned; the rest of each row is background.
//!
//! Unlike the chamfer passes ([`crate::chamfer`]), nothing depends on the
//! foreground's runs: the cost is the same on a silhouette, on a textured
//! real-video mask and on salt-and-pepper noise (where the chamfer passes'
//! per-run work is slowest). Outside the image is not background: a pixel
//! whose row and columns hold no background is `+inf`. The backward column
//! pass of a group of rows is done just before their row scans, while they
//! are in cache; the whole transform reads and writes the column buffer
//! once each way.

use crate::chamfer::{self, ChamferMask};
use crate::scan16::INF16;
#[cfg(target_arch = "x86_64")]
use crate::scan16::bytemuck_i16;
#[cfg(target_arch = "x86_64")]
use crate::scan16::sse2;
use crate::{DistMapError, Mask, Scratch, check_output, ensure};

/// `g` of a column without background above (or below), and any distance
/// not less than it: unreachable. Every real distance is below `w + h`,
/// which is kept under it, so `g` fits in 16 bits (half the memory traffic
/// of 32), signed for the SIMD scans (SSE2 has a signed 16-bit min).
const INF: u32 = INF16 as u32;

/// City-block distance of every pixel, `+inf` where no background pixel
/// can be reached.
pub fn distance(mask: &Mask, out: &mut [f32], scratch: &mut Scratch) -> Result<(), DistMapError> {
    check_output(mask, out.len())?;
    let (w, h) = (mask.width(), mask.height());
    if w == 0 || h == 0 {
        return Ok(());
    }
    if w + h >= INF as usize {
        return chamfer::distance(mask, &ChamferMask::cityblock(), out, scratch);
    }
    let g = ensure(&mut scratch.u16_a, w * h, 0);
    let any = ensure(&mut scratch.u8_a, w, 0);
    any.fill(0);
    // Columns, forward, branch-free (a textured mask would mispredict
    // every other pixel): `fg` is all ones on foreground, 0 on background.
    // `any` marks the columns holding foreground.
    const G_INF: u16 = INF16 as u16;
    let fg = |p: u8| ((p != 0) as u16).wrapping_neg();
    for ((d, &p), a) in g[..w].iter_mut().zip(mask.row(0)).zip(any.iter_mut()) {
        *d = G_INF & fg(p);
        *a |= p;
    }
    for y in 1..h {
        let (above, row) = g[(y - 1) * w..(y + 1) * w].split_at_mut(w);
        for (((d, &p), &u), a) in row
            .iter_mut()
            .zip(mask.row(y))
            .zip(above.iter())
            .zip(any.iter_mut())
        {
            *d = (u + 1).min(G_INF) & fg(p);
            *a |= p;
        }
    }
    // The columns scanned: the foreground's, one background column each
    // side, widened to whole SIMD blocks from x0.
    let (Some(first), Some(last)) = (
        any.iter().position(|&a| a != 0),
        any.iter().rposition(|&a| a != 0),
    ) else {
        out.fill(0.0);
        return Ok(());
    };
    let x0 = first.saturating_sub(1);
    let x1 = (last + 2).min(w);
    let x1 = (x0 + (x1 - x0).div_ceil(8) * 8).min(w);
    #[cfg(target_arch = "x86_64")]
    let k = sse2::K::new(1);
    // Columns backward, then the rows, four at a time from the bottom.
    let mut y = h;
    while y > 0 {
        let n = y.min(4);
        let top = y - n;
        for r in (top..y).rev() {
            if r + 1 < h {
                let (cur, below) = g[r * w..(r + 2) * w].split_at_mut(w);
                for (d, &b) in cur.iter_mut().zip(below.iter()) {
                    *d = (*d).min(b + 1);
                }
            }
        }
        for r in top..y {
            let o = &mut out[r * w..(r + 1) * w];
            o[..x0].fill(0.0);
            o[x1..].fill(0.0);
        }
        let rows = g[top * w..y * w]
            .chunks_exact_mut(w)
            .map(|r| &mut r[x0..x1]);
        let outs = out[top * w..y * w]
            .chunks_exact_mut(w)
            .map(|r| &mut r[x0..x1]);
        #[cfg(target_arch = "x86_64")]
        for (row, o) in rows.zip(outs) {
            // The values are at most INF16: the same bits as i16.
            let row: &mut [i16] = bytemuck_i16(row);
            sse2::scan(&k, [row], [o]);
        }
        #[cfg(not(target_arch = "x86_64"))]
        {
            let (mut rows, mut outs) = (rows, outs);
            if n == 4 {
                let g4: [&mut [u16]; 4] = std::array::from_fn(|_| rows.next().unwrap_or_default());
                let o4: [&mut [f32]; 4] = std::array::from_fn(|_| outs.next().unwrap_or_default());
                scan(g4, o4);
            } else {
                for (row, o) in rows.zip(outs) {
                    scan([row], [o]);
                }
            }
        }
        y = top;
    }
    Ok(())
}

#[cfg(not(target_arch = "x86_64"))]
fn to_f32(v: u32) -> f32 {
    if v >= INF { f32::INFINITY } else { v as f32 }
}

/// The 1-D L1 transform of `N` rows of `g` into `out`, the `N` scans
/// interleaved: a forward running minimum, kept as integers in the
/// output's bits, then a backward one that writes the distances.
#[cfg(not(target_arch = "x86_64"))]
fn scan<const N: usize>(g: [&mut [u16]; N], out: [&mut [f32]; N]) {
    let w = g[0].len();
    for i in 0..N {
        assert!(g[i].len() == w && out[i].len() == w);
    }
    let mut f = [INF; N];
    for x in 0..w {
        for i in 0..N {
            f[i] = (g[i][x] as u32).min(f[i] + 1);
            out[i][x] = f32::from_bits(f[i]);
        }
    }
    let mut f = [INF; N];
    for x in (0..w).rev() {
        for i in 0..N {
            f[i] = out[i][x].to_bits().min(f[i] + 1);
            out[i][x] = to_f32(f[i]);
        }
    }
}
