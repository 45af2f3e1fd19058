//! Chamfer distances: a mask of integer weights applied in two raster passes.
//!
//! Initialisation: 0 on background, +inf elsewhere. Forward pass, left to
//! right and top to bottom, with the forward half-mask (the steps that come
//! before the centre in raster order); backward pass, right to left and
//! bottom to top, with the backward half-mask (the same steps, reflected):
//! `DM(x, y) = min over the half-mask of DM(x + i, y + j) + M(i, j)`.
//!
//! The Rosenfeld–Pfaltz city-block and chessboard distances are the 3×3 masks
//! with unit weights (without and with diagonals), and are exact for their
//! metrics. `chamfer-3-4` and `chamfer-5-7-11` (Borgefors) approximate the
//! Euclidean distance; their results are reported divided by the unit weight.
//! Masks are data: [`ChamferMask::new`] takes any forward half-mask.
//!
//! Each row is done in two steps: the steps from earlier rows are
//! element-wise minima over whole rows (which the compiler vectorises), then
//! the steps within the row run as a serial scan. The image is padded by the
//! mask radius with +inf (outside the image is not background), so the inner
//! loops have no bounds tests.

use std::borrow::Cow;

use crate::{DistMapError, Mask, Scratch, check_output, ensure};

/// One step of a half-mask: the neighbour at (`dy`, `dx`) of the centre
/// (row offset, column offset) and the cost of moving from it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ChamferStep {
    pub dy: i32,
    pub dx: i32,
    pub weight: u32,
}

const fn step(dy: i32, dx: i32, weight: u32) -> ChamferStep {
    ChamferStep { dy, dx, weight }
}

const CITYBLOCK: [ChamferStep; 2] = [step(-1, 0, 1), step(0, -1, 1)];
const CHESSBOARD: [ChamferStep; 4] = [
    step(-1, -1, 1),
    step(-1, 0, 1),
    step(-1, 1, 1),
    step(0, -1, 1),
];
const CHAMFER_3_4: [ChamferStep; 4] = [
    step(-1, -1, 4),
    step(-1, 0, 3),
    step(-1, 1, 4),
    step(0, -1, 3),
];
const CHAMFER_5_7_11: [ChamferStep; 8] = [
    step(-2, -1, 11),
    step(-2, 1, 11),
    step(-1, -2, 11),
    step(-1, -1, 7),
    step(-1, 0, 5),
    step(-1, 1, 7),
    step(-1, 2, 11),
    step(0, -1, 5),
];

/// The largest mask radius accepted.
pub const MAX_RADIUS: usize = 8;
/// The largest step weight accepted (keeps every path sum far from overflow).
pub const MAX_WEIGHT: u32 = 1 << 16;
/// Value of an unreachable pixel in [`distance_raw`].
pub const UNREACHABLE: u32 = u32::MAX;
const INF: u32 = u32::MAX / 2;

/// A chamfer mask: its forward half and the unit weight (the weight of one
/// horizontal step, by which results are divided).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ChamferMask {
    forward: Cow<'static, [ChamferStep]>,
    unit: u32,
    radius: usize,
}

impl ChamferMask {
    /// A mask from its forward half: every step must come before the centre
    /// in raster order (`dy < 0`, or `dy == 0` and `dx < 0`), with a weight in
    /// `1..=MAX_WEIGHT` and offsets within [`MAX_RADIUS`]. The backward half
    /// is its point reflection.
    pub fn new(forward: Vec<ChamferStep>, unit: u32) -> Result<Self, DistMapError> {
        Self::build(Cow::Owned(forward), unit)
    }

    fn build(forward: Cow<'static, [ChamferStep]>, unit: u32) -> Result<Self, DistMapError> {
        let bad = |s: String| Err(DistMapError::InvalidChamferMask(s));
        if forward.is_empty() {
            return bad("the forward half-mask is empty".into());
        }
        if unit == 0 {
            return bad("the unit weight must be > 0".into());
        }
        let mut radius = 0;
        for (i, s) in forward.iter().enumerate() {
            if !(s.dy < 0 || (s.dy == 0 && s.dx < 0)) {
                return bad(format!(
                    "step {i} ({}, {}) does not precede the centre in raster order",
                    s.dy, s.dx
                ));
            }
            if s.weight == 0 || s.weight > MAX_WEIGHT {
                return bad(format!(
                    "step {i} has weight {}, expected 1..={MAX_WEIGHT}",
                    s.weight
                ));
            }
            let r = s.dy.unsigned_abs().max(s.dx.unsigned_abs()) as usize;
            if r > MAX_RADIUS {
                return bad(format!("step {i} reaches {r} pixels, at most {MAX_RADIUS}"));
            }
            if forward[..i].iter().any(|t| (t.dy, t.dx) == (s.dy, s.dx)) {
                return bad(format!("step {i} ({}, {}) appears twice", s.dy, s.dx));
            }
            radius = radius.max(r);
        }
        Ok(ChamferMask {
            forward,
            unit,
            radius,
        })
    }

    fn preset(steps: &'static [ChamferStep], unit: u32) -> Self {
        Self::build(Cow::Borrowed(steps), unit).expect("preset masks are valid")
    }

    /// Rosenfeld–Pfaltz city-block distance (4-neighbourhood, weight 1).
    pub fn cityblock() -> Self {
        Self::preset(&CITYBLOCK, 1)
    }
    /// Rosenfeld–Pfaltz chessboard distance (8-neighbourhood, weight 1).
    pub fn chessboard() -> Self {
        Self::preset(&CHESSBOARD, 1)
    }
    /// Borgefors 3-4, reported divided by 3.
    pub fn chamfer_3_4() -> Self {
        Self::preset(&CHAMFER_3_4, 3)
    }
    /// Borgefors 5-7-11 (5×5 with knight moves), reported divided by 5.
    pub fn chamfer_5_7_11() -> Self {
        Self::preset(&CHAMFER_5_7_11, 5)
    }

    pub fn forward(&self) -> &[ChamferStep] {
        &self.forward
    }
    /// The backward half-mask: the forward one reflected through the centre.
    pub fn backward(&self) -> impl Iterator<Item = ChamferStep> + '_ {
        self.forward.iter().map(|s| step(-s.dy, -s.dx, s.weight))
    }
    pub fn unit(&self) -> u32 {
        self.unit
    }
    pub fn radius(&self) -> usize {
        self.radius
    }
}

/// Chamfer distance divided by the unit weight, +inf where no background
/// pixel can be reached.
pub fn distance(
    mask: &Mask,
    cmask: &ChamferMask,
    out: &mut [f32],
    scratch: &mut Scratch,
) -> Result<(), DistMapError> {
    check_output(mask, out.len())?;
    let (buf, pw, r) = two_pass(mask, cmask, scratch)?;
    let w = mask.width();
    let inv = 1.0 / cmask.unit as f32;
    for y in 0..mask.height() {
        let src = &buf[(y + r) * pw + r..][..w];
        for (o, &v) in out[y * w..][..w].iter_mut().zip(src) {
            *o = if v >= INF {
                f32::INFINITY
            } else {
                v as f32 * inv
            };
        }
    }
    Ok(())
}

/// Integer chamfer distance (in weight units, not divided by the unit), with
/// [`UNREACHABLE`] where no background pixel can be reached.
pub fn distance_raw(
    mask: &Mask,
    cmask: &ChamferMask,
    out: &mut [u32],
    scratch: &mut Scratch,
) -> Result<(), DistMapError> {
    check_output(mask, out.len())?;
    let (buf, pw, r) = two_pass(mask, cmask, scratch)?;
    let w = mask.width();
    for y in 0..mask.height() {
        let src = &buf[(y + r) * pw + r..][..w];
        for (o, &v) in out[y * w..][..w].iter_mut().zip(src) {
            *o = if v >= INF { UNREACHABLE } else { v };
        }
    }
    Ok(())
}

/// Runs both passes into the padded scratch buffer; returns it with its
/// stride and padding.
fn two_pass<'s>(
    mask: &Mask,
    cmask: &ChamferMask,
    scratch: &'s mut Scratch,
) -> Result<(&'s [u32], usize, usize), DistMapError> {
    let (w, h, r) = (mask.width(), mask.height(), cmask.radius);
    // Path sums stay below INF + MAX_WEIGHT as long as the longest path does.
    let longest = (w + h) as u64 * MAX_WEIGHT as u64;
    if longest >= INF as u64 {
        return Err(DistMapError::TooLarge {
            width: w,
            height: h,
            max: (INF as u64 / MAX_WEIGHT as u64 / 2) as usize,
        });
    }
    let pw = w + 2 * r;
    let ph = h + 2 * r;
    let buf = ensure(&mut scratch.u32_a, pw * ph, INF);
    if w == 0 || h == 0 {
        return Ok((buf, pw, r));
    }
    // Padding: the first and last r rows, and r columns each side.
    buf[..r * pw].fill(INF);
    buf[(h + r) * pw..].fill(INF);
    for y in 0..h {
        let row = &mut buf[(y + r) * pw..][..pw];
        row[..r].fill(INF);
        row[r + w..].fill(INF);
    }

    let pwi = pw as isize;
    let same_row: &[ChamferStep] = &cmask.forward;
    let simple_scan = {
        let mut same = same_row.iter().filter(|s| s.dy == 0);
        match (same.next(), same.next()) {
            (Some(s), None) if s.dx == -1 => Some(s.weight),
            _ => None,
        }
    };

    // Forward pass.
    for y in 0..h {
        let start = (y + r) * pw + r;
        {
            let (before, cur) = buf.split_at_mut(start);
            let dst = &mut cur[..w];
            for (d, &m) in dst.iter_mut().zip(mask.row(y)) {
                *d = if m != 0 { INF } else { 0 };
            }
            for s in cmask.forward.iter().filter(|s| s.dy < 0) {
                let src = (start as isize + s.dy as isize * pwi + s.dx as isize) as usize;
                let wt = s.weight;
                for (d, &v) in dst.iter_mut().zip(&before[src..src + w]) {
                    *d = (*d).min(v + wt);
                }
            }
        }
        let row = &mut buf[start - r..start + w + r];
        match simple_scan {
            Some(wt) => {
                let mut left = row[r - 1];
                for v in &mut row[r..r + w] {
                    left = (*v).min(left + wt);
                    *v = left;
                }
            }
            None => {
                for x in r..r + w {
                    let mut best = row[x];
                    for s in cmask.forward.iter().filter(|s| s.dy == 0) {
                        best = best.min(row[(x as isize + s.dx as isize) as usize] + s.weight);
                    }
                    row[x] = best;
                }
            }
        }
    }

    // Backward pass.
    for y in (0..h).rev() {
        let start = (y + r) * pw + r;
        {
            let (cur, after) = buf.split_at_mut(start + w);
            let dst = &mut cur[start..];
            for s in cmask.forward.iter().filter(|s| s.dy < 0) {
                // The reflected step reads row y - dy (a later row).
                let src =
                    (start as isize - s.dy as isize * pwi - s.dx as isize) as usize - (start + w);
                let wt = s.weight;
                for (d, &v) in dst.iter_mut().zip(&after[src..src + w]) {
                    *d = (*d).min(v + wt);
                }
            }
        }
        let row = &mut buf[start - r..start + w + r];
        match simple_scan {
            Some(wt) => {
                let mut right = row[r + w];
                for v in row[r..r + w].iter_mut().rev() {
                    right = (*v).min(right + wt);
                    *v = right;
                }
            }
            None => {
                for x in (r..r + w).rev() {
                    let mut best = row[x];
                    for s in cmask.forward.iter().filter(|s| s.dy == 0) {
                        best = best.min(row[(x as isize - s.dx as isize) as usize] + s.weight);
                    }
                    row[x] = best;
                }
            }
        }
    }
    Ok((buf, pw, r))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn golden_3_4_and_5_7_11_around_one_background_pixel() {
        let mut px = [1u8; 25];
        px[12] = 0;
        let m = Mask::packed(&px, 5, 5).unwrap();
        let mut s = Scratch::new();
        let mut out = [0u32; 25];
        distance_raw(&m, &ChamferMask::chamfer_3_4(), &mut out, &mut s).unwrap();
        #[rustfmt::skip]
        assert_eq!(out, [
            8, 7, 6, 7, 8,
            7, 4, 3, 4, 7,
            6, 3, 0, 3, 6,
            7, 4, 3, 4, 7,
            8, 7, 6, 7, 8,
        ]);
        distance_raw(&m, &ChamferMask::chamfer_5_7_11(), &mut out, &mut s).unwrap();
        #[rustfmt::skip]
        assert_eq!(out, [
            14, 11, 10, 11, 14,
            11,  7,  5,  7, 11,
            10,  5,  0,  5, 10,
            11,  7,  5,  7, 11,
            14, 11, 10, 11, 14,
        ]);
        let mut f = [0f32; 25];
        distance(&m, &ChamferMask::chamfer_3_4(), &mut f, &mut s).unwrap();
        assert_eq!(f[0], 8.0 / 3.0);
    }

    #[test]
    fn octagon_of_the_chessboard_and_diamond_of_the_cityblock() {
        // A 7x7 foreground square with one background pixel in the middle:
        // the level sets are squares (chessboard) and diamonds (city block).
        let mut px = [1u8; 49];
        px[24] = 0;
        let m = Mask::packed(&px, 7, 7).unwrap();
        let mut s = Scratch::new();
        let mut out = [0u32; 49];
        distance_raw(&m, &ChamferMask::chessboard(), &mut out, &mut s).unwrap();
        for y in 0..7i32 {
            for x in 0..7i32 {
                assert_eq!(
                    out[(y * 7 + x) as usize],
                    (y - 3).abs().max((x - 3).abs()) as u32
                );
            }
        }
        distance_raw(&m, &ChamferMask::cityblock(), &mut out, &mut s).unwrap();
        for y in 0..7i32 {
            for x in 0..7i32 {
                assert_eq!(
                    out[(y * 7 + x) as usize],
                    ((y - 3).abs() + (x - 3).abs()) as u32
                );
            }
        }
        // 3-4 level set 6 (two units) is an octagon: straight runs of 6 along
        // the axes and 8 on the diagonals, never a circle or a square.
        distance_raw(&m, &ChamferMask::chamfer_3_4(), &mut out, &mut s).unwrap();
        assert_eq!(out[3 * 7 + 1], 6);
        assert_eq!(out[7 + 1], 8);
        assert_eq!(out[7 + 2], 7);
    }

    #[test]
    fn rejects_invalid_masks() {
        assert!(ChamferMask::new(vec![], 1).is_err());
        assert!(ChamferMask::new(vec![step(0, 1, 1)], 1).is_err());
        assert!(ChamferMask::new(vec![step(1, 0, 1)], 1).is_err());
        assert!(ChamferMask::new(vec![step(-1, 0, 0)], 1).is_err());
        assert!(ChamferMask::new(vec![step(-1, 0, 1)], 0).is_err());
        assert!(ChamferMask::new(vec![step(-9, 0, 1)], 1).is_err());
        assert!(ChamferMask::new(vec![step(-1, 0, 1), step(-1, 0, 2)], 1).is_err());
        assert!(ChamferMask::new(vec![step(-1, 0, 2), step(0, -1, 2), step(-3, 2, 7)], 2).is_ok());
    }
}
