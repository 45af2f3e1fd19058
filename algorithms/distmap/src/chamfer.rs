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
//! The 3×3 masks (chessboard, chamfer-3-4), when their distances fit 16
//! bits (on x86_64), take no notice of runs: per row, a pass is a vector
//! minimum over the finished row before it and a 1-D min-plus scan along
//! the row in SSE2 blocks, the same cost on every mask. The others: since
//! background pixels are 0 and stay 0, both passes visit only the
//! foreground runs of each row (found 32 bytes at a time), fast on a
//! silhouette, slow on a textured mask of many short runs. The image is
//! padded by the mask radius with +inf (outside the image is not
//! background), so the inner loops have no bounds tests, and the common
//! masks (2, 4 and 8 steps) get loops unrolled at compile time.

use std::borrow::Cow;

use crate::runs::{for_each_run, for_each_run_rev};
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
    let (w, inv) = (mask.width(), 1.0 / cmask.unit as f32);
    two_pass(mask, cmask, scratch, &mut Scaled { out, w, inv })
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
    let w = mask.width();
    two_pass(mask, cmask, scratch, &mut Raw { out, w })
}

/// Where the passes hand their finished rows.
trait Rows {
    /// A row of the 32-bit passes, [`INF`] where unreachable.
    fn wide(&mut self, y: usize, row: &[u32]);
    /// Columns `x0..` of a row of the 16-bit passes,
    /// [`crate::scan16::INF16`] where unreachable.
    #[cfg(target_arch = "x86_64")]
    fn narrow(&mut self, y: usize, x0: usize, row: &[i16]);
    /// Background (distance 0) at `xs` of row `y`.
    fn background(&mut self, y: usize, xs: std::ops::Range<usize>);
}

/// Rows divided by the unit weight, +inf where unreachable.
struct Scaled<'a> {
    out: &'a mut [f32],
    w: usize,
    inv: f32,
}

impl Rows for Scaled<'_> {
    fn wide(&mut self, y: usize, row: &[u32]) {
        for (o, &v) in self.out[y * self.w..][..self.w].iter_mut().zip(row) {
            *o = if v >= INF {
                f32::INFINITY
            } else {
                v as f32 * self.inv
            };
        }
    }
    #[cfg(target_arch = "x86_64")]
    fn narrow(&mut self, y: usize, x0: usize, row: &[i16]) {
        let out = &mut self.out[y * self.w + x0..][..row.len()];
        crate::scan16::sse2::to_f32(row, self.inv, out);
    }
    fn background(&mut self, y: usize, xs: std::ops::Range<usize>) {
        self.out[y * self.w..][xs].fill(0.0);
    }
}

/// Rows in weight units, [`UNREACHABLE`] where unreachable.
struct Raw<'a> {
    out: &'a mut [u32],
    w: usize,
}

impl Rows for Raw<'_> {
    fn wide(&mut self, y: usize, row: &[u32]) {
        for (o, &v) in self.out[y * self.w..][..self.w].iter_mut().zip(row) {
            *o = if v >= INF { UNREACHABLE } else { v };
        }
    }
    #[cfg(target_arch = "x86_64")]
    fn narrow(&mut self, y: usize, x0: usize, row: &[i16]) {
        let out = &mut self.out[y * self.w + x0..][..row.len()];
        crate::scan16::sse2::widen(row, UNREACHABLE, out);
    }
    fn background(&mut self, y: usize, xs: std::ops::Range<usize>) {
        self.out[y * self.w..][xs].fill(0);
    }
}

/// The most steps a half-mask of radius [`MAX_RADIUS`] can have.
const MAX_STEPS: usize = ((2 * MAX_RADIUS + 1) * (2 * MAX_RADIUS + 1)) / 2;

/// Runs both passes in the padded scratch buffer and hands each finished
/// row to `rows`, bottom to top.
///
/// Row y is initialised (0 on background, INF elsewhere) just before its
/// forward pass, and emitted just after its backward pass, while it is in
/// cache: the whole transform reads and writes the buffer once each way.
fn two_pass(
    mask: &Mask,
    cmask: &ChamferMask,
    scratch: &mut Scratch,
    rows: &mut impl Rows,
) -> Result<(), DistMapError> {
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
    if w == 0 || h == 0 {
        return Ok(());
    }
    let pw = w + 2 * r;
    #[cfg(target_arch = "x86_64")]
    if let Some(k) = kernel_3x3(cmask)
        && two_pass_3x3_i16(mask, k, scratch, rows)
    {
        return Ok(());
    }
    let buf = ensure(&mut scratch.u32_a, pw * (h + 2 * r), INF);
    // Padding: the first and last r rows, and r columns each side.
    buf[..r * pw].fill(INF);
    buf[(h + r) * pw..].fill(INF);
    for y in 0..h {
        let row = &mut buf[(y + r) * pw..][..pw];
        row[..r].fill(INF);
        row[r + w..].fill(INF);
    }
    let grid = Grid { mask, pw, r };
    let emit = |y, row: &[u32]| rows.wide(y, row);
    if let Some(k) = kernel_3x3(cmask) {
        grid.run(
            buf,
            |buf, start, row| forward_3x3(buf, start, pw, row, k),
            |buf, start, row| backward_3x3(buf, start, pw, row, k),
            emit,
        );
        return Ok(());
    }
    // The steps as offsets in the padded buffer, on the stack.
    let mut fwd = [(0isize, 0u32); MAX_STEPS];
    let mut bwd = [(0isize, 0u32); MAX_STEPS];
    let n = cmask.forward.len();
    for (i, s) in cmask.forward.iter().enumerate() {
        let off = s.dy as isize * pw as isize + s.dx as isize;
        fwd[i] = (off, s.weight);
        bwd[i] = (-off, s.weight);
    }
    if n == 8 {
        // 5-7-11: a fixed length, so the step loop unrolls.
        let f: [(isize, u32); 8] = fwd[..8].try_into().unwrap();
        let b: [(isize, u32); 8] = bwd[..8].try_into().unwrap();
        grid.run(
            buf,
            |buf, start, row| forward_steps(buf, start, row, &f),
            |buf, start, row| backward_steps(buf, start, row, &b),
            emit,
        );
    } else {
        let (f, b) = (&fwd[..n], &bwd[..n]);
        grid.run(
            buf,
            |buf, start, row| forward_steps(buf, start, row, f),
            |buf, start, row| backward_steps(buf, start, row, b),
            emit,
        );
    }
    Ok(())
}

/// The padded buffer's geometry, and the order of the passes.
struct Grid<'m, 'a> {
    mask: &'m Mask<'a>,
    pw: usize,
    r: usize,
}

impl Grid<'_, '_> {
    /// `forward(buf, start, mask_row)` and `backward(..)` finish one row whose
    /// column 0 is `buf[start]`.
    #[inline(always)]
    fn run(
        &self,
        buf: &mut [u32],
        mut forward: impl FnMut(&mut [u32], usize, &[u8]),
        mut backward: impl FnMut(&mut [u32], usize, &[u8]),
        mut emit: impl FnMut(usize, &[u32]),
    ) {
        let (w, h, pw, r) = (self.mask.width(), self.mask.height(), self.pw, self.r);
        for y in 0..h {
            let start = (y + r) * pw + r;
            let row = self.mask.row(y);
            for (d, &m) in buf[start..start + w].iter_mut().zip(row) {
                *d = if m != 0 { INF } else { 0 };
            }
            forward(buf, start, row);
        }
        for y in (0..h).rev() {
            let start = (y + r) * pw + r;
            backward(buf, start, self.mask.row(y));
            emit(y, &buf[start..start + w]);
        }
    }
}

/// The minimum over the steps of `buf[p + offset] + weight`, and `init`.
///
/// # Safety
/// Every `p + offset` must be inside `buf`: `p` is an interior pixel of the
/// buffer padded by the mask radius, and every offset stays within it.
#[inline(always)]
unsafe fn relax(buf: &[u32], p: usize, steps: &[(isize, u32)], init: u32) -> u32 {
    let mut best = init;
    for &(off, wt) in steps {
        // SAFETY: the caller guarantees the padded neighbourhood is in bounds.
        let v = unsafe { *buf.get_unchecked(p.wrapping_add_signed(off)) };
        best = best.min(v + wt);
    }
    best
}

/// Any mask, forward: the foreground runs left to right, pixel by pixel, so
/// every step a pixel reads (all before it in raster order) is finished.
#[inline(always)]
fn forward_steps(buf: &mut [u32], start: usize, row: &[u8], steps: &[(isize, u32)]) {
    for_each_run(row, |a, b| {
        for p in start + a..start + b {
            // SAFETY: p is interior; the padding covers the mask radius.
            buf[p] = unsafe { relax(buf, p, steps, INF) };
        }
    });
}

/// Any mask, backward: the runs right to left.
#[inline(always)]
fn backward_steps(buf: &mut [u32], start: usize, row: &[u8], steps: &[(isize, u32)]) {
    for_each_run_rev(row, |a, b| {
        for p in (start + a..start + b).rev() {
            // SAFETY: as above.
            buf[p] = unsafe { relax(buf, p, steps, buf[p]) };
        }
    });
}

/// A 3×3 mask whose distances fit 16 bits, without regard to runs: per
/// row, each pass is a vector minimum over the row before it (after it,
/// backward) and a 1-D min-plus scan along the row ([`crate::scan16`]).
/// The same recurrences as [`forward_3x3`] and [`backward_3x3`], so the
/// same values, but the same cost on every mask: on a textured one the
/// per-run passes spend their time finding hundreds of short runs a row.
/// Returns false (and does nothing) when the distances may not fit.
#[cfg(target_arch = "x86_64")]
fn two_pass_3x3_i16(mask: &Mask, k: [u32; 4], scratch: &mut Scratch, rows: &mut impl Rows) -> bool {
    use crate::runs::bounding_box;
    use crate::scan16::{INF16, bytemuck_i16, sse2};
    let (w, h) = (mask.width(), mask.height());
    // Every path sum of the passes is at most the heaviest step times the
    // steps of a path, fewer than w + h + 2; the scan needs 8 steps.
    let heaviest = k.iter().filter(|&&v| v != INF).max().copied().unwrap_or(1) as usize;
    if heaviest * (w + h + 2) >= INF16 as usize || 8 * k[3] as usize > INF16 as usize {
        return false;
    }
    let [ul, u, ur] = [k[0], k[1], k[2]].map(|v| if v == INF { INF16 } else { v as i16 });
    let scan = sse2::K::new(k[3] as i16);
    // The passes cover the foreground's bounding box and a ring of one
    // pixel round it (background, where the box is not at the image's
    // edge): a path to any background outside crosses the ring, so the
    // distances inside are those of the whole image, and the rest is 0.
    let Some((x0, x1, y0, y1)) = bounding_box(mask, ensure(&mut scratch.u8_a, w, 0)) else {
        (0..h).for_each(|y| rows.background(y, 0..w));
        return true;
    };
    let (x0, x1, y0, y1) = (
        x0.saturating_sub(1),
        (x1 + 1).min(w),
        y0.saturating_sub(1),
        (y1 + 1).min(h),
    );
    let (rw, rh) = (x1 - x0, y1 - y0);
    // Rows -1 and rh, and columns -1 and rw, are padding: never nearest.
    let pw = rw + 2;
    let buf = bytemuck_i16(ensure(&mut scratch.u16_a, pw * (rh + 2), 0));
    buf[..pw].fill(INF16);
    buf[(rh + 1) * pw..].fill(INF16);
    for y in 0..rh {
        let (before, rest) = buf.split_at_mut((y + 1) * pw);
        let (up, cur) = (&before[y * pw..], &mut rest[..pw]);
        cur[0] = INF16;
        cur[rw + 1] = INF16;
        let m = &mask.row(y0 + y)[x0..x1];
        sse2::forward_3x3(&scan, up, [ul, u, ur], m, &mut cur[1..=rw]);
    }
    (y1..h).rev().for_each(|y| rows.background(y, 0..w));
    for y in (0..rh).rev() {
        let (rest, after) = buf.split_at_mut((y + 2) * pw);
        let (cur, down) = (&mut rest[(y + 1) * pw..], &after[..pw]);
        sse2::backward_3x3(&scan, down, [ur, u, ul], &mut cur[1..=rw]);
        rows.background(y0 + y, 0..x0);
        rows.narrow(y0 + y, x0, &cur[1..=rw]);
        rows.background(y0 + y, x1..w);
    }
    (0..y0).rev().for_each(|y| rows.background(y, 0..w));
    true
}

/// The weights of a mask of radius 1 whose only same-row step is (0, -1):
/// up-left, up, up-right, left, with [`INF`] for an absent step (a sum with
/// INF never wins and cannot overflow, as every value is at most INF).
fn kernel_3x3(cmask: &ChamferMask) -> Option<[u32; 4]> {
    if cmask.radius != 1 {
        return None;
    }
    let mut k = [INF; 4];
    for s in cmask.forward.iter() {
        k[match (s.dy, s.dx) {
            (-1, -1) => 0,
            (-1, 0) => 1,
            (-1, 1) => 2,
            _ => 3, // (0, -1), the only other step of radius 1
        }] = s.weight;
    }
    (k[3] != INF).then_some(k)
}

/// A 3×3 mask, forward, carrying the left neighbour in a register so that
/// the serial dependency is one add and one min.
#[inline(always)]
fn forward_3x3(buf: &mut [u32], start: usize, pw: usize, row: &[u8], [ul, u, ur, l]: [u32; 4]) {
    let (before, cur) = buf.split_at_mut(start);
    // up[x] is column x - 1 of the row above.
    let up = &before[start - pw - 1..];
    for_each_run(row, |a, b| {
        let mut left = if a == 0 { INF } else { cur[a - 1] };
        for x in a..b {
            let t = (up[x] + ul).min(up[x + 1] + u).min(up[x + 2] + ur).min(INF);
            left = t.min(left + l);
            cur[x] = left;
        }
    });
}

/// A 3×3 mask, backward (the mask reflected, right to left).
#[inline(always)]
fn backward_3x3(buf: &mut [u32], start: usize, pw: usize, row: &[u8], [ul, u, ur, l]: [u32; 4]) {
    // cur[x] is column x of this row (cur[w] the right padding); down[x] is
    // column x - 1 of the row below.
    let (cur, down) = buf[start..].split_at_mut(pw - 1);
    for_each_run_rev(row, |a, b| {
        let mut right = cur[b];
        for x in (a..b).rev() {
            let t = cur[x]
                .min(down[x + 2] + ul)
                .min(down[x + 1] + u)
                .min(down[x] + ur);
            right = t.min(right + l);
            cur[x] = right;
        }
    });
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

    /// Distances past 16 bits take the 32-bit passes: a row of 12 000
    /// pixels whose only background pixel is its first, in 3-4 units
    /// (35 997 at the far end, beyond i16).
    #[test]
    fn distances_beyond_16_bits_are_exact() {
        let w = 12_000;
        let mut px = vec![1u8; w];
        px[0] = 0;
        let mask = Mask::packed(&px, w, 1).unwrap();
        let mut out = vec![0u32; w];
        distance_raw(
            &mask,
            &ChamferMask::chamfer_3_4(),
            &mut out,
            &mut Scratch::new(),
        )
        .unwrap();
        assert_eq!(out[w - 1], 3 * (w as u32 - 1));
        assert_eq!(out[1], 3);
    }
}
