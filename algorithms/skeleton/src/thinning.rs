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
// 8 is graph::VISITED.
/// Whether `ANCHOR` has been decided.
const KNOWN: u8 = 16;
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
    pad.resize(pw * (h + 2), 0);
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
    clean_up(&offs, scratch);
}

/// The neighbour offsets in the padded buffer, in bit order.
pub(crate) fn offsets(pw: usize) -> [isize; 8] {
    OFFSETS.map(|(dy, dx)| dy * pw as isize + dx)
}

#[inline(always)]
pub(crate) fn code(pad: &[u8], p: usize, offs: &[isize; 8]) -> u8 {
    let mut n = 0u8;
    for (k, &o) in offs.iter().enumerate() {
        n |= (pad[p.wrapping_add_signed(o)] & FG) << k;
    }
    n
}

/// Padded index -> image index.
#[inline(always)]
pub(crate) fn unpad(p: usize, pw: usize) -> usize {
    (p / pw - 1) * (pw - 2) + (p % pw - 1)
}

/// Whether p is a ridge point of the shape's distance map (decided once, on
/// the original shape, and remembered): no neighbour climbs by half a pixel
/// per pixel; and, at the rim (D < 1.5), a local maximum too, so that the
/// discretisation of a round end cap (a tip pixel at D = 1 next to one at
/// √2) holds no branch, while a line one or two pixels thin is all ridge.
#[inline]
fn is_anchor(pad: &mut [u8], rad: &[f32], p: usize, offs: &[isize; 8]) -> bool {
    if pad[p] & KNOWN == 0 {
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
            let rise = rq - d;
            climbs |= rise >= 0.5 * step;
            higher |= rise > 0.0;
        }
        pad[p] |= KNOWN
            | if !climbs && (d >= 1.5 || !higher) {
                ANCHOR
            } else {
                0
            };
    }
    pad[p] & ANCHOR != 0
}

fn medial(offs: &[isize; 8], scratch: &mut Scratch) {
    let Scratch {
        pad,
        buckets,
        skel,
        rad,
        ..
    } = scratch;
    // Bucket keys: quarter-pixel levels of the distance value.
    let key = |p: usize| (rad[p] * 4.0) as usize;
    let max_key = skel.iter().map(|&p| key(p as usize)).max().unwrap_or(0);
    if buckets.len() < max_key + 1 {
        buckets.resize_with(max_key + 1, Vec::new);
    }
    for b in buckets.iter_mut() {
        b.clear();
    }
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
            if pad[p] & FG == 0 {
                continue;
            }
            // End points go too (they are simple): only anchors hold a
            // branch, so a limb's axis ends at the centre of its end cap.
            if !SIMPLE[code(pad, p, offs) as usize] || is_anchor(pad, rad, p, offs) {
                continue;
            }
            pad[p] &= !FG;
            for &o in offs {
                let q = p.wrapping_add_signed(o);
                if pad[q] & (FG | QUEUED) == FG {
                    pad[q] |= QUEUED;
                    let kq = key(q).max(k);
                    buckets[kq].push(q as u32);
                }
            }
        }
    }
    skel.retain(|&p| pad[p as usize] & FG != 0);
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
pub(crate) fn clean_up(offs: &[isize; 8], scratch: &mut Scratch) {
    let Scratch {
        pad,
        list,
        skel,
        rad,
        ..
    } = scratch;
    // Listed with this bit: a ridge end, resolved after the removals.
    const END: u32 = 1 << 31;
    loop {
        list.clear();
        for &p in skel.iter() {
            let n = code(pad, p as usize, offs);
            if removable(pad, p as usize, n) {
                list.push(p);
            } else if ridge_end(pad, p as usize, n) {
                list.push(p | END);
            }
        }
        list.sort_unstable_by(|&a, &b| {
            let r = |p: u32| rad[(p & !END) as usize];
            (a & END)
                .cmp(&(b & END))
                .then(r(a).total_cmp(&r(b)))
                .then(a.cmp(&b))
        });
        let mut removed = false;
        for &p in list.iter() {
            let (end, p) = (p & END != 0, (p & !END) as usize);
            let n = code(pad, p, offs);
            if !end {
                if removable(pad, p, n) {
                    pad[p] &= !FG;
                    removed = true;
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
            match neighbour {
                Some(k) => pad[p.wrapping_add_signed(offs[k])] &= !FG,
                None if SIMPLE[n as usize] => pad[p] &= !FG,
                None => continue,
            }
            removed = true;
        }
        skel.retain(|&p| pad[p as usize] & FG != 0);
        if !removed {
            return;
        }
    }
}
