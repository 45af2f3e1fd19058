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
    let k = sse2::K::new();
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

/// The same memory as `i16` (every value is at most `i16::MAX`).
#[cfg(target_arch = "x86_64")]
fn bytemuck_i16(v: &mut [u16]) -> &mut [i16] {
    // SAFETY: u16 and i16 have the same size and alignment, and every bit
    // pattern is valid for both; the borrow is carried over.
    unsafe { std::slice::from_raw_parts_mut(v.as_mut_ptr() as *mut i16, v.len()) }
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

/// Largest `g`/distance of the SIMD scans (signed 16 bits): unreachable.
const INF16: i16 = i16::MAX;

#[cfg(target_arch = "x86_64")]
mod sse2 {
    use super::INF16;
    use std::arch::x86_64::*;

    /// The constants of both scans.
    pub struct K {
        f1: __m128i,
        f2: __m128i,
        f4: __m128i,
        up: __m128i,
        b1: __m128i,
        b2: __m128i,
        b4: __m128i,
        down: __m128i,
        one: __m128i,
        two: __m128i,
        four: __m128i,
        inf: __m128i,
        inf_f: __m128,
    }

    impl K {
        pub fn new() -> K {
            // SAFETY: SSE2 is part of x86_64.
            unsafe {
                K {
                    f1: _mm_setr_epi16(INF16, 0, 0, 0, 0, 0, 0, 0),
                    f2: _mm_setr_epi16(INF16, INF16, 0, 0, 0, 0, 0, 0),
                    f4: _mm_setr_epi16(INF16, INF16, INF16, INF16, 0, 0, 0, 0),
                    up: _mm_setr_epi16(1, 2, 3, 4, 5, 6, 7, 8),
                    b1: _mm_setr_epi16(0, 0, 0, 0, 0, 0, 0, INF16),
                    b2: _mm_setr_epi16(0, 0, 0, 0, 0, 0, INF16, INF16),
                    b4: _mm_setr_epi16(0, 0, 0, 0, INF16, INF16, INF16, INF16),
                    down: _mm_setr_epi16(8, 7, 6, 5, 4, 3, 2, 1),
                    one: _mm_set1_epi16(1),
                    two: _mm_set1_epi16(2),
                    four: _mm_set1_epi16(4),
                    inf: _mm_set1_epi16(INF16),
                    inf_f: _mm_set1_ps(f32::INFINITY),
                }
            }
        }
    }

    /// One block forward: the prefix minimum of `v` with +1 per lane, then
    /// the carry of the block before; returns it and the next carry.
    #[inline(always)]
    unsafe fn fwd(k: &K, mut v: __m128i, carry: __m128i) -> (__m128i, __m128i) {
        unsafe {
            v = _mm_min_epi16(
                v,
                _mm_adds_epi16(_mm_or_si128(_mm_slli_si128(v, 2), k.f1), k.one),
            );
            v = _mm_min_epi16(
                v,
                _mm_adds_epi16(_mm_or_si128(_mm_slli_si128(v, 4), k.f2), k.two),
            );
            v = _mm_min_epi16(
                v,
                _mm_adds_epi16(_mm_or_si128(_mm_slli_si128(v, 8), k.f4), k.four),
            );
            v = _mm_min_epi16(v, _mm_adds_epi16(carry, k.up));
            let t = _mm_shufflehi_epi16(v, 0xFF);
            (v, _mm_unpackhi_epi64(t, t))
        }
    }

    /// One block backward, mirrored.
    #[inline(always)]
    unsafe fn bwd(k: &K, mut v: __m128i, carry: __m128i) -> (__m128i, __m128i) {
        unsafe {
            v = _mm_min_epi16(
                v,
                _mm_adds_epi16(_mm_or_si128(_mm_srli_si128(v, 2), k.b1), k.one),
            );
            v = _mm_min_epi16(
                v,
                _mm_adds_epi16(_mm_or_si128(_mm_srli_si128(v, 4), k.b2), k.two),
            );
            v = _mm_min_epi16(
                v,
                _mm_adds_epi16(_mm_or_si128(_mm_srli_si128(v, 8), k.b4), k.four),
            );
            v = _mm_min_epi16(v, _mm_adds_epi16(carry, k.down));
            let t = _mm_shufflelo_epi16(v, 0x00);
            (v, _mm_unpacklo_epi64(t, t))
        }
    }

    /// Writes the 8 distances of `v` at `o` as f32, INF16 as +inf.
    #[inline(always)]
    unsafe fn store_f32(k: &K, v: __m128i, o: *mut f32) {
        unsafe {
            let zero = _mm_setzero_si128();
            let is_inf = _mm_cmpeq_epi16(v, k.inf);
            let lo = _mm_cvtepi32_ps(_mm_unpacklo_epi16(v, zero));
            let hi = _mm_cvtepi32_ps(_mm_unpackhi_epi16(v, zero));
            let m_lo = _mm_castsi128_ps(_mm_unpacklo_epi16(is_inf, is_inf));
            let m_hi = _mm_castsi128_ps(_mm_unpackhi_epi16(is_inf, is_inf));
            _mm_storeu_ps(
                o,
                _mm_or_ps(_mm_andnot_ps(m_lo, lo), _mm_and_ps(m_lo, k.inf_f)),
            );
            _mm_storeu_ps(
                o.add(4),
                _mm_or_ps(_mm_andnot_ps(m_hi, hi), _mm_and_ps(m_hi, k.inf_f)),
            );
        }
    }

    /// The 1-D L1 transform of `R` rows at once (their block chains
    /// interleaved, so that one row's carry latency hides behind the
    /// other's work): `g` in place as scratch, the distances into `out`.
    pub fn scan<const R: usize>(k: &K, g: [&mut [i16]; R], out: [&mut [f32]; R]) {
        let w = g[0].len();
        for r in 0..R {
            assert!(g[r].len() == w && out[r].len() == w);
        }
        let blocks = w / 8;
        let gp = g.map(|r| r.as_mut_ptr());
        let op = out.map(|r| r.as_mut_ptr());
        // SAFETY: SSE2 is part of x86_64; block b is elements 8b..8b + 8,
        // inside every row (8 * blocks <= w), and the tails are indexed
        // below w.
        unsafe {
            let mut carry = [k.inf; R];
            for b in 0..blocks {
                for r in 0..R {
                    let p = gp[r].add(8 * b) as *mut __m128i;
                    let (v, c) = fwd(k, _mm_loadu_si128(p), carry[r]);
                    _mm_storeu_si128(p, v);
                    carry[r] = c;
                }
            }
            for r in 0..R {
                // The tail, forward from the last block's last value, then
                // backward from the end.
                let mut f = if blocks > 0 {
                    *gp[r].add(8 * blocks - 1)
                } else {
                    INF16
                };
                for x in 8 * blocks..w {
                    f = (*gp[r].add(x)).min(f.saturating_add(1));
                    *gp[r].add(x) = f;
                }
                let mut f = INF16;
                for x in (8 * blocks..w).rev() {
                    f = (*gp[r].add(x)).min(f.saturating_add(1));
                    *op[r].add(x) = if f == INF16 { f32::INFINITY } else { f as f32 };
                }
                carry[r] = _mm_set1_epi16(f);
            }
            for b in (0..blocks).rev() {
                for r in 0..R {
                    let p = gp[r].add(8 * b) as *const __m128i;
                    let (v, c) = bwd(k, _mm_loadu_si128(p), carry[r]);
                    store_f32(k, v, op[r].add(8 * b));
                    carry[r] = c;
                }
            }
        }
    }
}
