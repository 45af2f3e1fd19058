//! Brute force: D(p) = min dist(p, q) over every background pixel q.
//!
//! O(foreground × background) and slow by design: these are the references
//! that every fast method is tested against, kept as plain as possible.

use crate::{Mask, Scratch, Spacing};

fn background_pixels(mask: &Mask, scratch: &mut Scratch) {
    scratch.vec2.clear();
    for y in 0..mask.height() {
        for (x, &p) in mask.row(y).iter().enumerate() {
            if p == 0 {
                scratch.vec2.push([y as i32, x as i32]);
            }
        }
    }
}

/// Writes `f(min over background q of cost(p, q))` for every foreground p.
fn brute(
    mask: &Mask,
    out: &mut [f32],
    scratch: &mut Scratch,
    cost: impl Fn(i64, i64) -> f64,
    finish: impl Fn(f64) -> f64,
) {
    background_pixels(mask, scratch);
    let bg = &scratch.vec2;
    let w = mask.width();
    for y in 0..mask.height() {
        for (x, &p) in mask.row(y).iter().enumerate() {
            out[y * w + x] = if p == 0 {
                0.0
            } else {
                let best = bg
                    .iter()
                    .map(|q| cost(q[0] as i64 - y as i64, q[1] as i64 - x as i64))
                    .fold(f64::INFINITY, f64::min);
                finish(best) as f32
            };
        }
    }
}

/// Exact Euclidean distance with pixel spacing `(row, col)`.
pub fn euclidean(
    mask: &Mask,
    spacing: Spacing,
    out: &mut [f32],
    scratch: &mut Scratch,
) -> Result<(), crate::DistMapError> {
    crate::check_output(mask, out.len())?;
    let (sr, sc) = (spacing.row, spacing.col);
    brute(
        mask,
        out,
        scratch,
        |dy, dx| (sr * dy as f64).powi(2) + (sc * dx as f64).powi(2),
        f64::sqrt,
    );
    Ok(())
}

/// Exact squared Euclidean distance with pixel spacing, in f64 (for tests
/// that compare squared distances exactly).
pub fn euclidean_squared(mask: &Mask, spacing: Spacing) -> Vec<f64> {
    let mut out = vec![0f64; mask.len()];
    let w = mask.width();
    let bg: Vec<(i64, i64)> = (0..mask.height())
        .flat_map(|y| (0..w).map(move |x| (y, x)))
        .filter(|&(y, x)| !mask.is_foreground(y, x))
        .map(|(y, x)| (y as i64, x as i64))
        .collect();
    for y in 0..mask.height() {
        for x in 0..w {
            if mask.is_foreground(y, x) {
                out[y * w + x] = bg
                    .iter()
                    .map(|&(qy, qx)| {
                        let dy = spacing.row * (qy - y as i64) as f64;
                        let dx = spacing.col * (qx - x as i64) as f64;
                        dy * dy + dx * dx
                    })
                    .fold(f64::INFINITY, f64::min);
            }
        }
    }
    out
}

/// Exact city-block (L1) distance.
pub fn cityblock(
    mask: &Mask,
    out: &mut [f32],
    scratch: &mut Scratch,
) -> Result<(), crate::DistMapError> {
    crate::check_output(mask, out.len())?;
    brute(
        mask,
        out,
        scratch,
        |dy, dx| (dy.abs() + dx.abs()) as f64,
        |d| d,
    );
    Ok(())
}

/// Exact chessboard (L∞) distance.
pub fn chessboard(
    mask: &Mask,
    out: &mut [f32],
    scratch: &mut Scratch,
) -> Result<(), crate::DistMapError> {
    crate::check_output(mask, out.len())?;
    brute(
        mask,
        out,
        scratch,
        |dy, dx| dy.abs().max(dx.abs()) as f64,
        |d| d,
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hand_worked_3x3() {
        // Background at the top-left corner only.
        let px = [0, 1, 1, 1, 1, 1, 1, 1, 1];
        let m = Mask::packed(&px, 3, 3).unwrap();
        let mut s = Scratch::new();
        let mut out = [0f32; 9];
        cityblock(&m, &mut out, &mut s).unwrap();
        assert_eq!(out, [0., 1., 2., 1., 2., 3., 2., 3., 4.]);
        chessboard(&m, &mut out, &mut s).unwrap();
        assert_eq!(out, [0., 1., 2., 1., 1., 2., 2., 2., 2.]);
        euclidean(&m, Spacing { row: 2.0, col: 1.0 }, &mut out, &mut s).unwrap();
        assert_eq!(out[1], 1.0);
        assert_eq!(out[3], 2.0);
        assert_eq!(out[8], (16.0f32 + 4.0).sqrt());
    }
}
