//! 1-D min-plus scans of 16-bit rows with a constant step, in 8-lane
//! SSE2 blocks: `v(x) = min(v(x), v(x ∓ 1) + step)` forward or backward.
//! Within a block, a prefix minimum in three shifted steps (`v = min(v,
//! shift_k(v) + k·step)`, k = 1, 2, 4); then the carry of the block before
//! (`carry + step·(1..=8)`). The city block's row transform; the 3×3
//! chamfer passes (each block's minimum across from the row before, fused
//! with its scan along the row); the rows' conversion to the outputs.

/// The same memory as `i16` (every value is at most `i16::MAX`).
#[cfg(target_arch = "x86_64")]
pub(crate) fn bytemuck_i16(v: &mut [u16]) -> &mut [i16] {
    // SAFETY: u16 and i16 have the same size and alignment, and every bit
    // pattern is valid for both; the borrow is carried over.
    unsafe { std::slice::from_raw_parts_mut(v.as_mut_ptr() as *mut i16, v.len()) }
}

/// Largest `g`/distance of the SIMD scans (signed 16 bits): unreachable.
pub(crate) const INF16: i16 = i16::MAX;

#[cfg(target_arch = "x86_64")]
pub(crate) mod sse2 {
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
        step: i16,
    }

    impl K {
        /// The constants of scans whose cost is `step` per column
        /// (`8 * step` must fit i16).
        pub fn new(step: i16) -> K {
            let s = step;
            // SAFETY: SSE2 is part of x86_64.
            unsafe {
                K {
                    f1: _mm_setr_epi16(INF16, 0, 0, 0, 0, 0, 0, 0),
                    f2: _mm_setr_epi16(INF16, INF16, 0, 0, 0, 0, 0, 0),
                    f4: _mm_setr_epi16(INF16, INF16, INF16, INF16, 0, 0, 0, 0),
                    up: _mm_setr_epi16(s, 2 * s, 3 * s, 4 * s, 5 * s, 6 * s, 7 * s, 8 * s),
                    b1: _mm_setr_epi16(0, 0, 0, 0, 0, 0, 0, INF16),
                    b2: _mm_setr_epi16(0, 0, 0, 0, 0, 0, INF16, INF16),
                    b4: _mm_setr_epi16(0, 0, 0, 0, INF16, INF16, INF16, INF16),
                    down: _mm_setr_epi16(8 * s, 7 * s, 6 * s, 5 * s, 4 * s, 3 * s, 2 * s, s),
                    one: _mm_set1_epi16(s),
                    two: _mm_set1_epi16(2 * s),
                    four: _mm_set1_epi16(4 * s),
                    step: s,
                    inf: _mm_set1_epi16(INF16),
                    inf_f: _mm_set1_ps(f32::INFINITY),
                }
            }
        }
    }

    /// One block forward: the prefix minimum of `v` with +step per lane, then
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

    /// `out[x] = src[x] * scale` as f32, with [`INF16`] as +inf.
    pub fn to_f32(src: &[i16], scale: f32, out: &mut [f32]) {
        let w = src.len();
        assert!(out.len() == w);
        let blocks = w / 8;
        let (s, o) = (src.as_ptr(), out.as_mut_ptr());
        // SAFETY: SSE2 is part of x86_64; block b is src[8b..8b + 8] and
        // out[8b..8b + 8], inside both.
        unsafe {
            let (zero, inf16) = (_mm_setzero_si128(), _mm_set1_epi16(INF16));
            let (sc, inf) = (_mm_set1_ps(scale), _mm_set1_ps(f32::INFINITY));
            for b in 0..blocks {
                let v = _mm_loadu_si128(s.add(8 * b) as *const __m128i);
                let is_inf = _mm_cmpeq_epi16(v, inf16);
                for (half, m, p) in [
                    (
                        _mm_unpacklo_epi16(v, zero),
                        _mm_unpacklo_epi16(is_inf, is_inf),
                        0,
                    ),
                    (
                        _mm_unpackhi_epi16(v, zero),
                        _mm_unpackhi_epi16(is_inf, is_inf),
                        4,
                    ),
                ] {
                    let f = _mm_mul_ps(_mm_cvtepi32_ps(half), sc);
                    let m = _mm_castsi128_ps(m);
                    let r = _mm_or_ps(_mm_andnot_ps(m, f), _mm_and_ps(m, inf));
                    _mm_storeu_ps(o.add(8 * b + p), r);
                }
            }
        }
        for (o, &v) in out[8 * blocks..].iter_mut().zip(&src[8 * blocks..]) {
            *o = if v == INF16 {
                f32::INFINITY
            } else {
                v as f32 * scale
            };
        }
    }

    /// `out[x] = src[x]` widened, with [`INF16`] as `inf`.
    pub fn widen(src: &[i16], inf: u32, out: &mut [u32]) {
        let w = src.len();
        assert!(out.len() == w);
        let blocks = w / 8;
        let (s, o) = (src.as_ptr(), out.as_mut_ptr());
        // SAFETY: SSE2 is part of x86_64; block b is src[8b..8b + 8] and
        // out[8b..8b + 8], inside both.
        unsafe {
            let (zero, inf16, inf32) = (
                _mm_setzero_si128(),
                _mm_set1_epi16(INF16),
                _mm_set1_epi32(inf as i32),
            );
            for b in 0..blocks {
                let v = _mm_loadu_si128(s.add(8 * b) as *const __m128i);
                let is_inf = _mm_cmpeq_epi16(v, inf16);
                for (half, m, p) in [
                    (
                        _mm_unpacklo_epi16(v, zero),
                        _mm_unpacklo_epi16(is_inf, is_inf),
                        0,
                    ),
                    (
                        _mm_unpackhi_epi16(v, zero),
                        _mm_unpackhi_epi16(is_inf, is_inf),
                        4,
                    ),
                ] {
                    let r = _mm_or_si128(_mm_andnot_si128(m, half), _mm_and_si128(m, inf32));
                    _mm_storeu_si128(o.add(8 * b + p) as *mut __m128i, r);
                }
            }
        }
        for (o, &v) in out[8 * blocks..].iter_mut().zip(&src[8 * blocks..]) {
            *o = if v == INF16 { inf } else { v as u32 };
        }
    }

    /// One row of a 3×3 pass, forward: `cur[x] = min over i of
    /// src[x + i] + weights[i]` (saturating; `src` is the row before,
    /// `cur.len() + 2` values from column -1), 0 where `mask` is 0 (background), then the
    /// scan `cur[x] = min(cur[x], cur[x - 1] + step)` from +inf at the left;
    /// one block at a time, in registers.
    pub fn forward_3x3(k: &K, src: &[i16], weights: [i16; 3], mask: &[u8], cur: &mut [i16]) {
        let w = cur.len();
        assert!(src.len() == w + 2 && mask.len() == w);
        let blocks = w / 8;
        let (s, c) = (src.as_ptr(), cur.as_mut_ptr());
        // SAFETY: SSE2 is part of x86_64; block b reads src[8b..8b + 10]
        // and mask[8b..8b + 8] and writes cur[8b..8b + 8], inside them.
        let mut f = unsafe {
            let wv = weights.map(|v| _mm_set1_epi16(v));
            let zero = _mm_setzero_si128();
            let mut carry = k.inf;
            for b in 0..blocks {
                let x = 8 * b;
                let t = across(s.add(x), &wv);
                let m8 = _mm_loadl_epi64(mask.as_ptr().add(x) as *const __m128i);
                let bg = _mm_cmpeq_epi8(m8, zero);
                let t = _mm_andnot_si128(_mm_unpacklo_epi8(bg, bg), t);
                let (v, next) = fwd(k, t, carry);
                _mm_storeu_si128(c.add(x) as *mut __m128i, v);
                carry = next;
            }
            _mm_extract_epi16(carry, 0) as i16
        };
        for x in 8 * blocks..w {
            let t = (0..3).map(|i| src[x + i].saturating_add(weights[i])).min();
            let t = if mask[x] == 0 { 0 } else { t.unwrap_or(INF16) };
            f = t.min(f.saturating_add(k.step));
            cur[x] = f;
        }
    }

    /// One row of a 3×3 pass, backward: `cur[x] = min(cur[x], min over i of
    /// src[x + i] + weights[i])` (`src` is the row after, from column -1),
    /// then the scan `cur[x] = min(cur[x], cur[x + 1] + step)` from +inf
    /// at the right.
    pub fn backward_3x3(k: &K, src: &[i16], weights: [i16; 3], cur: &mut [i16]) {
        let w = cur.len();
        assert!(src.len() == w + 2);
        let blocks = w / 8;
        let mut f = INF16;
        for x in (8 * blocks..w).rev() {
            let t = (0..3).map(|i| src[x + i].saturating_add(weights[i])).min();
            f = cur[x].min(t.unwrap_or(INF16)).min(f.saturating_add(k.step));
            cur[x] = f;
        }
        let (s, c) = (src.as_ptr(), cur.as_mut_ptr());
        // SAFETY: as in `forward_3x3`.
        unsafe {
            let wv = weights.map(|v| _mm_set1_epi16(v));
            let mut carry = _mm_set1_epi16(f);
            for b in (0..blocks).rev() {
                let x = 8 * b;
                let q = c.add(x) as *mut __m128i;
                let t = _mm_min_epi16(_mm_loadu_si128(q), across(s.add(x), &wv));
                let (v, next) = bwd(k, t, carry);
                _mm_storeu_si128(q, v);
                carry = next;
            }
        }
    }

    /// `min over i of s[i..i + 8] + w[i]`, saturating.
    #[inline(always)]
    unsafe fn across(s: *const i16, w: &[__m128i; 3]) -> __m128i {
        // SAFETY: the caller's: s[..10] is readable.
        unsafe {
            let mut t = _mm_adds_epi16(_mm_loadu_si128(s as *const __m128i), w[0]);
            for (i, wi) in w.iter().enumerate().skip(1) {
                let v = _mm_loadu_si128(s.add(i) as *const __m128i);
                t = _mm_min_epi16(t, _mm_adds_epi16(v, *wi));
            }
            t
        }
    }
}
