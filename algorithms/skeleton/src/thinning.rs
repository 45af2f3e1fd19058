//! Skeleton extraction by thinning: `medial` (distance-ordered homotopic
//! thinning), and the classic parallel `zhang-suen` and `guo-hall`.
//!
//! Every method removes only simple points (see [`crate::topology`]), so the
//! skeleton has the components and holes of the shape, and ends with the
//! same clean-up: the simple points still left, other than end points, are
//! removed in order of increasing radius until none is left. The result is
//! one pixel thin in the sense that no pixel can be removed without changing
//! the topology or shortening a branch.
//!
//! `medial` (Pudney, "Distance-ordered homotopic thinning", 1998): pixels
//! are visited in order of increasing distance value (a bucket queue, FIFO
//! within a bucket, so ties go by raster order and the result is
//! deterministic); a pixel is removed when it is simple and not an anchor,
//! end points included, so that branches are held by anchors alone and a
//! branch ends where its ridge ends; the clean-up then keeps end points.
//! Anchors are the ridge points of the distance map: no neighbour q climbs
//! faster than half a pixel per pixel, `D(q) − D(p) < ½·|pq|`, and, where
//! D < 1.5, no neighbour is higher at all. A limb of a capsule keeps its axis, which ends at
//! the centre of its end cap.
//!
//! The parallel methods mark their candidates on the image as it was at the
//! start of each sub-iteration, as published; candidates are then deleted one
//! by one only if still simple, which mends their known faults (Zhang–Suen
//! deletes a 2×2 square outright) without changing them elsewhere.

use skelstream_distmap::Mask;

use crate::topology::{OFFSETS, SIMPLE, degree};
use crate::{Scratch, SkeletonError, check_len};

/// A skeleton extraction method.
#[derive(
    Clone, Copy, Debug, PartialEq, Eq, Hash, Default, serde::Serialize, serde::Deserialize,
)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "kebab-case")]
pub enum Method {
    /// Thinning ordered by the distance map (keeps the medial axis).
    #[default]
    Medial,
    /// Zhang–Suen parallel thinning.
    ZhangSuen,
    /// Guo–Hall parallel thinning.
    GuoHall,
}

impl Method {
    pub const ALL: [Method; 3] = [Method::Medial, Method::ZhangSuen, Method::GuoHall];
    pub fn name(self) -> &'static str {
        match self {
            Method::Medial => "medial",
            Method::ZhangSuen => "zhang-suen",
            Method::GuoHall => "guo-hall",
        }
    }
}

impl std::str::FromStr for Method {
    type Err = SkeletonError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Method::ALL
            .into_iter()
            .find(|m| m.name() == s)
            .ok_or_else(|| SkeletonError::UnknownMethod(s.to_string()))
    }
}

impl std::fmt::Display for Method {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

pub(crate) const FG: u8 = 1;
const ANCHOR: u8 = 2;
const QUEUED: u8 = 4;
/// A ridge point of the shape's distance map (see [`mark_ridges`]).
const RIDGE: u8 = 16;
/// Foreground of the shape before thinning.
const SHAPE: u8 = 32;

/// The radius of a pixel: its distance value, or, where the shape has no
/// background at all (distance +inf), its distance to the image border.
#[inline]
pub fn radius(dist: &[f32], w: usize, h: usize, i: usize) -> f32 {
    let d = dist[i];
    if d.is_finite() {
        d
    } else {
        let (y, x) = (i / w, i % w);
        (y + 1).min(x + 1).min(h - y).min(w - x) as f32
    }
}

/// The skeleton of `mask` into `out` (1 on skeleton pixels, 0 elsewhere),
/// with `dist` its distance map (for example the EDT of `distmap`).
pub fn thin(
    method: Method,
    mask: &Mask,
    dist: &[f32],
    out: &mut [u8],
    scratch: &mut Scratch,
) -> Result<(), SkeletonError> {
    let (w, h) = (mask.width(), mask.height());
    check_len("distance map", w, h, dist.len())?;
    check_len("skeleton output", w, h, out.len())?;
    if w == 0 || h == 0 {
        return Ok(());
    }
    load_padded(mask, dist, scratch);
    thin_padded(method, w, scratch);
    store_padded(&scratch.pad, w, h, out);
    Ok(())
}

/// Copies a mask into the padded buffer (one pixel of 0 all round), lists
/// its foreground pixels (padded indices, raster order) in `skel`, and
/// their radii in the padded `rad`, so the hot loops need no index
/// arithmetic. `rad` is only meaningful on the foreground of the mask: it
/// is not cleared (elsewhere it holds old values, always masked by FG).
pub(crate) fn load_padded(mask: &Mask, dist: &[f32], scratch: &mut Scratch) {
    let (w, h) = (mask.width(), mask.height());
    let pw = w + 2;
    let Scratch { pad, skel, rad, .. } = scratch;
    pad.clear();
    // Four bytes more, for [`code`]'s word loads of the last row.
    pad.resize(pw * (h + 2) + 4, 0);
    if rad.len() < pw * (h + 2) {
        rad.resize(pw * (h + 2), 0.0);
    }
    skel.clear();
    for y in 0..h {
        let row = mask.row(y);
        let start = (y + 1) * pw + 1;
        let mut x = 0;
        while x < w {
            // Background 16 bytes at a time.
            if x + 16 <= w && u128::from_ne_bytes(row[x..x + 16].try_into().unwrap()) == 0 {
                x += 16;
                continue;
            }
            if row[x] != 0 {
                pad[start + x] = FG | SHAPE;
                rad[start + x] = radius(dist, w, h, y * w + x);
                skel.push((start + x) as u32);
            }
            x += 1;
        }
    }
}

/// The padded buffer's foreground into `out` (0/1).
pub(crate) fn store_padded(pad: &[u8], w: usize, h: usize, out: &mut [u8]) {
    let pw = w + 2;
    for y in 0..h {
        for (o, &p) in out[y * w..][..w]
            .iter_mut()
            .zip(&pad[(y + 1) * pw + 1..][..w])
        {
            *o = p & FG;
        }
    }
}

/// Thins the shape held in `scratch.pad` (listed in `scratch.skel`).
pub(crate) fn thin_padded(method: Method, w: usize, scratch: &mut Scratch) {
    let offs = offsets(w + 2);
    match method {
        Method::Medial => medial(&offs, scratch),
        Method::ZhangSuen | Method::GuoHall => parallel(method, &offs, scratch),
    }
    clean_up(&offs, scratch, true);
}

/// The neighbour offsets in the padded buffer, in bit order.
pub(crate) fn offsets(pw: usize) -> [isize; 8] {
    OFFSETS.map(|(dy, dx)| dy * pw as isize + dx)
}

/// The neighbourhood code of padded pixel `p` (bit k set where neighbour
/// k is foreground): each of its three rows read as one word, the FG bit
/// of three bytes gathered by one multiplication, the nine raster bits
/// then put in ring order by a table.
#[inline(always)]
pub(crate) fn code(pad: &[u8], p: usize, offs: &[isize; 8]) -> u8 {
    ring(rows(pad, p, offs), 0)
}

/// The three rows of `p`'s neighbourhood, a word each (its bytes 0–2).
#[inline(always)]
fn rows(pad: &[u8], p: usize, offs: &[isize; 8]) -> [u32; 3] {
    let pw = offs[0].unsigned_abs();
    let word = |i: usize| u32::from_le_bytes(pad[i..i + 4].try_into().unwrap());
    // The middle row as two bytes: the pixel just before may have just
    // been stored (thinning's queue runs in raster order), and a word load
    // over a byte just stored waits for the store to land (no forwarding).
    let mid = pad[p - 1] as u32 | (pad[p + 1] as u32) << 16;
    [word(p - pw - 1), mid, word(p + pw - 1)]
}

/// The ring code of bit `shift` of the eight bytes around the centre of
/// `rows` (see [`code`]).
#[inline(always)]
fn ring(rows: [u32; 3], shift: u32) -> u8 {
    // Bit `shift` of bytes 0, 1, 2 (bits 0, 8, 16 once shifted) to bits
    // 14, 15, 16: the multiplier's shifts (14, 7, 0) put them there and
    // nothing else (the other products land on bits 0, 7, 8, 22, 23, 30).
    let bits =
        |word: u32, mask: u32| ((word >> shift & mask).wrapping_mul(0x4081) >> 14) as usize & 7;
    let top = bits(rows[0], 0x0001_0101);
    let mid = bits(rows[1], 0x0001_0001);
    let bottom = bits(rows[2], 0x0001_0101);
    RING[top | mid << 3 | bottom << 6]
}

/// Raster neighbourhood (bits: NW, N, NE; W, centre, E; SW, S, SE) to
/// ring order (bit k = `OFFSETS[k]`).
static RING: [u8; 512] = {
    // Raster bit of each ring bit.
    const FROM: [usize; 8] = [1, 2, 5, 8, 7, 6, 3, 0];
    let mut t = [0u8; 512];
    let mut r = 0;
    while r < 512 {
        let mut k = 0;
        while k < 8 {
            t[r] |= ((r >> FROM[k]) as u8 & 1) << k;
            k += 1;
        }
        r += 1;
    }
    t
};

/// Padded index -> image index.
#[inline(always)]
pub(crate) fn unpad(p: usize, pw: usize) -> usize {
    (p / pw - 1) * (pw - 2) + (p % pw - 1)
}

/// Division by a width fixed for a frame, by one multiplication instead
/// of a `div` (which takes tens of cycles): exact for every dividend below
/// 2³² (Lemire, Kaser and Kurz, "Faster remainder by direct computation",
/// 2019: M = ⌈2⁶⁴ / d⌉, n / d = ⌊M·n / 2⁶⁴⌋).
#[derive(Clone, Copy, Debug)]
pub(crate) struct Divisor {
    d: u64,
    m: u64,
}

impl Divisor {
    /// `d` ≥ 1 (M = 2⁶⁴ for d = 1, kept as 0 and read as the identity).
    pub(crate) fn new(d: usize) -> Self {
        let d = d as u64;
        Divisor {
            d,
            m: (u64::MAX / d).wrapping_add(1),
        }
    }

    /// (n / d, n % d), for n < 2³².
    #[inline(always)]
    pub(crate) fn div_rem(self, n: usize) -> (usize, usize) {
        debug_assert!(n <= u32::MAX as usize);
        let q = if self.m == 0 {
            n as u64
        } else {
            ((self.m as u128 * n as u128) >> 64) as u64
        };
        (q as usize, n - (q * self.d) as usize)
    }
}

/// Marks `RIDGE` on the shape's ridge points (decided on the original
/// shape, before thinning; `medial`'s anchors are those of them it meets
/// as simple points): no neighbour climbs by half a pixel per pixel; and,
/// at the rim (D < 1.5), a local maximum too, so that the discretisation
/// of a round end cap (a tip pixel at D = 1 next to one at √2) holds no
/// branch, while a line one or two pixels thin is all ridge.
///
/// Whole rows at a time over the rows of the shape (`skel` lists it), so
/// that it vectorises (4 pixels an instruction in SSE2, the baseline
/// x86-64): the radii of three rows, 0 off the shape, and per pixel the
/// highest of its side and of its diagonal neighbours. (A neighbour
/// climbs when its rise, rq − D, reaches half its step; rounding is
/// monotonic, so that the highest neighbour's rise is the highest rise.)
fn mark_ridges(pw: usize, scratch: &mut Scratch) {
    let Scratch {
        pad,
        skel,
        rad,
        ridge,
        ..
    } = scratch;
    let (Some(&first), Some(&last)) = (skel.first(), skel.last()) else {
        return;
    };
    let w = pw - 2;
    ridge.clear();
    ridge.resize(3 * pw + 2 * w, 0.0);
    let (rows, maxima) = ridge.split_at_mut(3 * pw);
    let (side, diagonal) = maxima.split_at_mut(w);
    let masked = |pad: &[u8], y: usize, out: &mut [f32]| {
        for ((o, &p), &r) in out
            .iter_mut()
            .zip(&pad[y * pw..][..pw])
            .zip(&rad[y * pw..][..pw])
        {
            *o = if p & SHAPE != 0 { r } else { 0.0 };
        }
    };
    let max = |a: f32, b: f32| if a > b { a } else { b };
    let (y0, y1) = (first as usize / pw, last as usize / pw);
    // Padded row y in slot y mod 3.
    let slot = |y: usize| y % 3 * pw;
    for y in [y0 - 1, y0] {
        masked(pad, y, &mut rows[slot(y)..][..pw]);
    }
    for y in y0..=y1 {
        masked(pad, y + 1, &mut rows[slot(y + 1)..][..pw]);
        let (up, cur, down) = (
            &rows[slot(y - 1)..][..pw],
            &rows[slot(y)..][..pw],
            &rows[slot(y + 1)..][..pw],
        );
        for (x, (s, g)) in side.iter_mut().zip(diagonal.iter_mut()).enumerate() {
            *s = max(max(up[x + 1], down[x + 1]), max(cur[x], cur[x + 2]));
            *g = max(max(up[x], up[x + 2]), max(down[x], down[x + 2]));
        }
        let half_diagonal = 0.5 * std::f32::consts::SQRT_2;
        for (((p, &d), &s), &g) in pad[y * pw + 1..][..w]
            .iter_mut()
            .zip(&cur[1..])
            .zip(side.iter())
            .zip(diagonal.iter())
        {
            let climbs = (s - d >= 0.5) | (g - d >= half_diagonal);
            let higher = max(s, g) > d;
            let ridge = (*p & SHAPE != 0) & !climbs & ((d >= 1.5) | !higher);
            *p |= RIDGE * ridge as u8;
        }
    }
}

fn medial(offs: &[isize; 8], scratch: &mut Scratch) {
    mark_ridges(offs[0].unsigned_abs(), scratch);
    let Scratch {
        pad,
        starts,
        order,
        fifo,
        skel,
        rad,
        list: keys,
        ..
    } = scratch;
    // Bucket keys: quarter-pixel levels of the distance value.
    keys.clear();
    keys.extend(skel.iter().map(|&p| (rad[p as usize] * 4.0) as u32));
    let max_key = keys.iter().copied().max().unwrap_or(0) as usize;
    // The pixels by key, in raster order within a key (a counting sort):
    // bucket k is order[starts[k]..starts[k + 1]].
    starts.clear();
    starts.resize(max_key + 2, 0);
    for &k in keys.iter() {
        starts[k as usize + 1] += 1;
    }
    for k in 1..starts.len() {
        starts[k] += starts[k - 1];
    }
    order.clear();
    order.resize(skel.len(), 0);
    for (&p, &k) in skel.iter().zip(keys.iter()) {
        let at = &mut starts[k as usize];
        order[*at as usize] = p;
        *at += 1;
        pad[p as usize] |= QUEUED;
    }
    // The scatter moved each start to the next bucket's: bucket k is now
    // order[k == 0 ? 0 : starts[k - 1]..starts[k]].
    let mut begin = 0;
    for &end in &starts[..=max_key] {
        // A bucket's pixels, then those put back in the queue while it is
        // emptied, first in first out. They are all of this bucket: a
        // pixel back in the queue was taken out of it once, from a bucket
        // no later than this one and no earlier than its own key.
        for &p in &order[begin as usize..end as usize] {
            visit(pad, p as usize, offs, fifo);
        }
        begin = end;
        let mut cursor = 0;
        while cursor < fifo.len() {
            let p = fifo[cursor] as usize;
            cursor += 1;
            visit(pad, p, offs, fifo);
        }
        fifo.clear();
    }
    skel.retain(|&p| pad[p as usize] & FG != 0);
}

/// `medial`'s step at pixel `p`, just taken out of the queue: removed if
/// simple and not a ridge point (marked an anchor if a simple ridge
/// point), its foreground neighbours then put back in the queue (`fifo`)
/// unless they are in it.
#[inline(always)]
fn visit(pad: &mut [u8], p: usize, offs: &[isize; 8], fifo: &mut Vec<u32>) {
    // Every load before this step's one store: a word load over a byte
    // just stored waits for the store to land (no forwarding).
    let words = rows(pad, p, offs);
    let v = pad[p] & !QUEUED;
    // End points go too (they are simple): only anchors hold a branch, so
    // a limb's axis ends at the centre of its end cap.
    let n = ring(words, 0);
    if v & FG == 0 || !SIMPLE[n as usize] {
        pad[p] = v;
        return;
    }
    if v & RIDGE != 0 {
        pad[p] = v | ANCHOR;
        return;
    }
    pad[p] = v & !FG;
    // Its foreground neighbours not in the queue, in bit order (most often
    // none: read from the same words, so that the common case takes no
    // loop).
    let mut bits = n & !ring(words, QUEUED.trailing_zeros());
    while bits != 0 {
        let q = p.wrapping_add_signed(offs[bits.trailing_zeros() as usize]);
        bits &= bits - 1;
        pad[q] |= QUEUED;
        fifo.push(q as u32);
    }
}

/// Zhang–Suen (1984) or Guo–Hall (1989, algorithm A1), two sub-iterations
/// each, until nothing changes.
fn parallel(method: Method, offs: &[isize; 8], scratch: &mut Scratch) {
    let Scratch {
        pad,
        skel: list,
        marked,
        ..
    } = scratch;
    loop {
        let mut changed = false;
        for iter in 0..2 {
            marked.clear();
            for &p in list.iter() {
                let n = code(pad, p as usize, offs);
                let b = |k: usize| (n >> k) & 1; // p2 = b(0) = N, ..., p9 = b(7) = NW
                let (p2, p3, p4, p5, p6, p7, p8, p9) =
                    (b(0), b(1), b(2), b(3), b(4), b(5), b(6), b(7));
                let delete = match method {
                    Method::ZhangSuen => {
                        let transitions =
                            (0..8).filter(|&k| b(k) == 0 && b((k + 1) % 8) == 1).count();
                        let count = n.count_ones();
                        let (m1, m2) = if iter == 0 {
                            (p2 & p4 & p6, p4 & p6 & p8)
                        } else {
                            (p2 & p4 & p8, p2 & p6 & p8)
                        };
                        transitions == 1 && (2..=6).contains(&count) && m1 == 0 && m2 == 0
                    }
                    _ => {
                        let nb = |v: u8| v ^ 1;
                        let c = (nb(p2) & (p3 | p4))
                            + (nb(p4) & (p5 | p6))
                            + (nb(p6) & (p7 | p8))
                            + (nb(p8) & (p9 | p2));
                        let n1 = (p9 | p2) + (p3 | p4) + (p5 | p6) + (p7 | p8);
                        let n2 = (p2 | p3) + (p4 | p5) + (p6 | p7) + (p8 | p9);
                        let nn = n1.min(n2);
                        let m = if iter == 0 {
                            (p6 | p7 | nb(p9)) & p8
                        } else {
                            (p2 | p3 | nb(p5)) & p4
                        };
                        c == 1 && (2..=3).contains(&nn) && m == 0
                    }
                };
                if delete {
                    marked.push(p);
                }
            }
            for &p in marked.iter() {
                let p = p as usize;
                let n = code(pad, p, offs);
                if degree(n) >= 2 && SIMPLE[n as usize] {
                    pad[p] &= !FG;
                    changed = true;
                }
            }
            list.retain(|&p| pad[p as usize] & FG != 0);
        }
        if !changed {
            break;
        }
    }
}

/// Whether the clean-up may remove pixel `p`, of neighbourhood `n`:
/// simple, and not an end point (one neighbour), nor the end of a ridge two
/// pixels wide (see [`ridge_end`]).
#[inline]
fn removable(pad: &[u8], p: usize, n: u8) -> bool {
    SIMPLE[n as usize] && degree(n) >= 2 && !ridge_end(pad, p, n)
}

/// Whether `p` ends a ridge two pixels wide: an anchor of `medial` whose
/// two neighbours touch each other (side by side in the ring). Every pixel
/// of such a band has two neighbours or more, so that, removed as simple
/// points, the band was eaten pair by pair from its end down to its
/// junction: a diagonal limb's ridge is such a band, and its branch was
/// lost whole.
#[inline]
fn ridge_end(pad: &[u8], p: usize, n: u8) -> bool {
    degree(n) == 2 && n & n.rotate_right(1) != 0 && pad[p] & ANCHOR != 0
}

/// Removes the simple points that are not end points, smallest radius
/// first, until there is none. The end of a ridge two pixels wide is kept
/// and made an end point: of the triangle it makes with its neighbours,
/// one neighbour goes (the side one first), or, where neither may, the end
/// itself.
///
/// Each pass lists the pixels that may go and the ridge ends, sorted, then
/// removes them. Only the first pass of a `full` clean-up looks at every
/// pixel. After a pass, a pixel that may go, or is a ridge end, has had a
/// neighbour removed since: had its neighbourhood not changed, it would
/// have been listed the pass before and removed then (a ridge end always
/// is resolved: its two neighbours touch, so that it is simple itself).
/// So every later pass, and a clean-up that is not `full`, looks only at
/// the neighbours of the pixels removed since (`scratch.removed`, padded
/// indices; whoever removes pixels between two clean-ups lists them there)
/// and lists the same pixels as a look at every pixel would. `skel` is
/// brought up to date at the end.
pub(crate) fn clean_up(offs: &[isize; 8], scratch: &mut Scratch, full: bool) {
    let Scratch {
        pad,
        list,
        skel,
        rad,
        removed,
        ..
    } = scratch;
    // Listed with this bit: a ridge end, resolved after the removals.
    const END: u32 = 1 << 31;
    let mut first = full;
    loop {
        list.clear();
        let mut classify = |p: u32| {
            let n = code(pad, p as usize, offs);
            if removable(pad, p as usize, n) {
                list.push(p);
            } else if ridge_end(pad, p as usize, n) {
                list.push(p | END);
            }
        };
        if first {
            removed.clear();
            skel.iter().for_each(|&p| classify(p));
        } else {
            for &r in removed.iter() {
                for &o in offs {
                    let q = (r as usize).wrapping_add_signed(o);
                    if pad[q] & FG != 0 {
                        classify(q as u32);
                    }
                }
            }
        }
        first = false;
        list.sort_unstable_by(|&a, &b| {
            let r = |p: u32| rad[(p & !END) as usize];
            (a & END)
                .cmp(&(b & END))
                .then(r(a).total_cmp(&r(b)))
                .then(a.cmp(&b))
        });
        // (A pixel next to two removed pixels is listed twice.)
        list.dedup();
        removed.clear();
        for &p in list.iter() {
            let (end, p) = (p & END != 0, (p & !END) as usize);
            let n = code(pad, p, offs);
            if !end {
                if removable(pad, p, n) {
                    pad[p] &= !FG;
                    removed.push(p as u32);
                }
                continue;
            }
            if pad[p] & FG == 0 || !ridge_end(pad, p, n) {
                continue;
            }
            // The side neighbour (even bits: N, E, S, W) first.
            let side_first = [0, 2, 4, 6, 1, 3, 5, 7];
            let neighbour = side_first.into_iter().find(|&k| {
                n >> k & 1 == 1 && {
                    let nq = code(pad, p.wrapping_add_signed(offs[k]), offs);
                    SIMPLE[nq as usize] && degree(nq) >= 2
                }
            });
            let gone = match neighbour {
                Some(k) => p.wrapping_add_signed(offs[k]),
                None if SIMPLE[n as usize] => p,
                None => continue,
            };
            pad[gone] &= !FG;
            removed.push(gone as u32);
        }
        if removed.is_empty() {
            skel.retain(|&p| pad[p as usize] & FG != 0);
            return;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use skelstream_distmap::{Method as DistMethod, Scratch as DistScratch, Spacing, distance_map};

    /// The neighbourhood code read one neighbour at a time.
    fn code_ref(pad: &[u8], p: usize, offs: &[isize; 8]) -> u8 {
        let mut n = 0u8;
        for (k, &o) in offs.iter().enumerate() {
            n |= (pad[p.wrapping_add_signed(o)] & FG) << k;
        }
        n
    }

    /// Every 3×3 pattern, with flags other than FG about, at the last
    /// pixel of a padded buffer as `load_padded` makes it (so that the
    /// word loads reach its slack). Seen failing with two ring bits of
    /// the table swapped.
    #[test]
    fn the_code_matches_the_reference_on_every_neighbourhood() {
        let (w, h) = (5usize, 4usize);
        let pw = w + 2;
        let offs = offsets(pw);
        let p = h * pw + w;
        for pattern in 0..512u32 {
            let mut pad = vec![0u8; pw * (h + 2) + 4];
            for (bit, (dy, dx)) in (-1..=1isize)
                .flat_map(|dy| (-1..=1isize).map(move |dx| (dy, dx)))
                .enumerate()
            {
                let q = p.wrapping_add_signed(dy * pw as isize + dx);
                // Other flags on every pixel: only FG may count.
                pad[q] = SHAPE | RIDGE | QUEUED | (pattern >> bit & 1) as u8;
            }
            assert_eq!(
                code(&pad, p, &offs),
                code_ref(&pad, p, &offs),
                "{pattern:09b}"
            );
        }
    }

    /// A xorshift generator: the tests' random numbers, seeded.
    fn xorshift(seed: u64) -> impl FnMut() -> u64 {
        let mut state = seed | 1;
        move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            state
        }
    }

    #[test]
    fn the_divisor_divides_exactly() {
        // Every width up to 9000 and the largest, against `/` and `%` on
        // dividends spread over the whole u32 range, its ends included.
        let mut next = xorshift(0x2545_f491_4f6c_dd1d);
        for d in (1..=9000).chain([u32::MAX as usize - 1, u32::MAX as usize]) {
            let div = Divisor::new(d);
            let mut dividends = vec![
                0,
                1,
                d - 1,
                d,
                d + 1,
                u32::MAX as usize - 1,
                u32::MAX as usize,
            ];
            for _ in 0..50 {
                let r = next();
                dividends.extend([r as u32 as usize, (r >> 42) as usize]);
            }
            // (`div_rem` takes dividends below 2³² only.)
            dividends.retain(|&n| n <= u32::MAX as usize);
            for n in dividends {
                assert_eq!(div.div_rem(n), (n / d, n % d), "{n} / {d}");
            }
        }
    }

    /// A ridge point decided one neighbour at a time, as `medial` did.
    fn ridge_ref(pad: &[u8], rad: &[f32], p: usize, offs: &[isize; 8]) -> bool {
        if pad[p] & SHAPE == 0 {
            return false;
        }
        let d = rad[p];
        let (mut climbs, mut higher) = (false, false);
        for (k, &o) in offs.iter().enumerate() {
            let step = if k % 2 == 1 {
                std::f32::consts::SQRT_2
            } else {
                1.0
            };
            let q = p.wrapping_add_signed(o);
            let rq = if pad[q] & SHAPE != 0 { rad[q] } else { 0.0 };
            climbs |= rq - d >= 0.5 * step;
            higher |= rq - d > 0.0;
        }
        !climbs && (d >= 1.5 || !higher)
    }

    /// Squares of random sizes (so that there are regions with ridges and
    /// not only specks) and diagonal bands one to four pixels wide (whose
    /// ridges are two pixels wide: ridge ends for the clean-up), with
    /// their EDT, loaded into `scratch`.
    fn random_shape(w: usize, h: usize, seed: u64, density: u32, scratch: &mut Scratch) {
        let mut next = xorshift(seed);
        let mut px = vec![0u8; w * h];
        for _ in 0..(density as usize * w * h / 400).max(1) {
            let (x, y, r) = (
                next() as usize % w,
                next() as usize % h,
                next() as usize % 6,
            );
            for yy in y.saturating_sub(r)..(y + r + 1).min(h) {
                for xx in x.saturating_sub(r)..(x + r + 1).min(w) {
                    px[yy * w + xx] = 1;
                }
            }
        }
        for _ in 0..(density as usize * (w + h) / 400) {
            let (x, y) = (next() as usize % w, next() as usize % h);
            let (len, wide, left) = (
                next() as usize % 24,
                1 + next() as usize % 4,
                next().is_multiple_of(2),
            );
            for i in 0..len {
                for j in 0..wide {
                    let (xx, yy) = (
                        if left {
                            (x + j).wrapping_sub(i)
                        } else {
                            x + i + j
                        },
                        y + i,
                    );
                    if xx < w && yy < h {
                        px[yy * w + xx] = 1;
                    }
                }
            }
        }
        let mask = Mask::new(&px, w, h, w).unwrap();
        let mut dist = vec![0f32; w * h];
        distance_map(
            DistMethod::Edt,
            &mask,
            Spacing::UNIT,
            &mut dist,
            &mut DistScratch::new(),
        )
        .unwrap();
        load_padded(&mask, &dist, scratch);
    }

    /// `medial` as Pudney's bucket queue reads: one queue per key, a
    /// pixel put back in the queue under the higher of its key and the
    /// current one, its neighbours looked at one by one.
    fn medial_ref(offs: &[isize; 8], scratch: &mut Scratch) {
        mark_ridges(offs[0].unsigned_abs(), scratch);
        let Scratch { pad, skel, rad, .. } = scratch;
        let key = |p: usize| (rad[p] * 4.0) as usize;
        let max_key = skel.iter().map(|&p| key(p as usize)).max().unwrap_or(0);
        let mut buckets = vec![Vec::new(); max_key + 1];
        for &p in skel.iter() {
            pad[p as usize] |= QUEUED;
            buckets[key(p as usize)].push(p);
        }
        for k in 0..=max_key {
            let mut cursor = 0;
            while cursor < buckets[k].len() {
                let p = buckets[k][cursor] as usize;
                cursor += 1;
                pad[p] &= !QUEUED;
                let n = code_ref(pad, p, offs);
                if pad[p] & FG == 0 || !SIMPLE[n as usize] {
                    continue;
                }
                if pad[p] & RIDGE != 0 {
                    pad[p] |= ANCHOR;
                    continue;
                }
                pad[p] &= !FG;
                for &o in offs {
                    let q = p.wrapping_add_signed(o);
                    if pad[q] & FG != 0 && pad[q] & QUEUED == 0 {
                        pad[q] |= QUEUED;
                        buckets[key(q).max(k)].push(q as u32);
                    }
                }
            }
        }
        skel.retain(|&p| pad[p as usize] & FG != 0);
    }

    proptest! {
        /// `medial` (one sorted array, one queue for the pixels put back,
        /// the neighbours to put back read from the code) thins as the
        /// textbook bucket queue does, anchors included, on random shapes.
        /// Seen failing with no pixel ever put back, which the skeleton
        /// crate's other tests and the 21 corpus masks did not see.
        #[test]
        fn medial_matches_the_reference_queue(
            w in 1usize..48,
            h in 1usize..48,
            seed in any::<u64>(),
            density in 0u32..=100,
        ) {
            let (mut fast, mut slow) = (Scratch::new(), Scratch::new());
            random_shape(w, h, seed, density, &mut fast);
            random_shape(w, h, seed, density, &mut slow);
            let offs = offsets(w + 2);
            medial(&offs, &mut fast);
            medial_ref(&offs, &mut slow);
            prop_assert_eq!(&fast.skel, &slow.skel);
            prop_assert_eq!(&fast.pad, &slow.pad);
        }

        /// A clean-up that looks only around the pixels removed since the
        /// last does what one looking at every
        /// pixel does: on random shapes thinned and cleaned, then with
        /// random skeleton pixels removed, as pruning does. Seen failing
        /// with the removed pixels' diagonal neighbours left out.
        #[test]
        fn the_clean_up_around_the_removed_pixels_is_the_full_one(
            w in 1usize..48,
            h in 1usize..48,
            seed in any::<u64>(),
            density in 0u32..=100,
            cut in 1u64..8,
        ) {
            let (mut around, mut full) = (Scratch::new(), Scratch::new());
            let offs = offsets(w + 2);
            for scratch in [&mut around, &mut full] {
                random_shape(w, h, seed, density, scratch);
                medial(&offs, scratch);
                clean_up(&offs, scratch, true);
                let Scratch { pad, skel, removed, .. } = scratch;
                for (k, &p) in skel.iter().enumerate() {
                    if (k as u64 ^ seed).is_multiple_of(cut + 1) {
                        pad[p as usize] &= !FG;
                        removed.push(p);
                    }
                }
                skel.retain(|&p| pad[p as usize] & FG != 0);
            }
            clean_up(&offs, &mut around, false);
            clean_up(&offs, &mut full, true);
            prop_assert_eq!(&around.skel, &full.skel);
            prop_assert_eq!(&around.pad, &full.pad);
        }

        /// The ridge points marked row by row are those of the rule pixel
        /// by pixel, on random shapes with their EDT (and an empty
        /// mask). Seen failing with the diagonal's half step 0.5, and
        /// against the first version, which kept its three rows in the
        /// wrong slots unless the shape's first row was 1 modulo 3 (the
        /// corpus's masks all were: their skeletons came out the same).
        #[test]
        fn the_ridges_match_the_reference(
            w in 1usize..40,
            h in 1usize..40,
            seed in any::<u64>(),
            density in 0u32..=100,
        ) {
            let mut scratch = Scratch::new();
            random_shape(w, h, seed, density, &mut scratch);
            let offs = offsets(w + 2);
            mark_ridges(w + 2, &mut scratch);
            for &p in &scratch.skel {
                let p = p as usize;
                prop_assert_eq!(
                    scratch.pad[p] & RIDGE != 0,
                    ridge_ref(&scratch.pad, &scratch.rad, p, &offs),
                    "pixel {} of {}x{}", unpad(p, w + 2), w, h
                );
            }
        }
    }
}
