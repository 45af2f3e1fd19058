//! Foreground runs of a mask row, skipping background 32 bytes at a time
//! (an OR-reduction the compiler vectorises): silhouettes are mostly
//! background, and the fast methods work only where there is foreground.

const CHUNK: usize = 32;

#[inline(always)]
fn is_zero(chunk: &[u8]) -> bool {
    chunk.iter().fold(0u8, |a, &b| a | b) == 0
}

/// The maximal runs of nonzero bytes of a row, left to right, as
/// `(start, end)` with `end` exclusive. An iterator rather than a callback,
/// so that its user's loop body is compiled with its user's target features.
pub struct Runs<'a> {
    row: &'a [u8],
    x: usize,
}

impl Iterator for Runs<'_> {
    type Item = (usize, usize);
    #[inline(always)]
    fn next(&mut self) -> Option<(usize, usize)> {
        let (row, w) = (self.row, self.row.len());
        let mut x = self.x;
        while x + CHUNK <= w && is_zero(&row[x..x + CHUNK]) {
            x += CHUNK;
        }
        while x < w && row[x] == 0 {
            x += 1;
        }
        if x == w {
            self.x = x;
            return None;
        }
        let a = x;
        while x < w && row[x] != 0 {
            x += 1;
        }
        self.x = x;
        Some((a, x))
    }
}

/// The runs of `row`, left to right.
#[inline(always)]
pub fn runs(row: &[u8]) -> Runs<'_> {
    Runs { row, x: 0 }
}

/// Calls `f(start, end)` for each maximal run of nonzero bytes, left to right
/// (`end` exclusive).
#[inline(always)]
pub fn for_each_run(row: &[u8], mut f: impl FnMut(usize, usize)) {
    for (a, b) in runs(row) {
        f(a, b);
    }
}

/// The same runs, right to left.
#[inline]
pub fn for_each_run_rev(row: &[u8], mut f: impl FnMut(usize, usize)) {
    let mut x = row.len();
    while x > 0 {
        while x >= CHUNK && is_zero(&row[x - CHUNK..x]) {
            x -= CHUNK;
        }
        while x > 0 && row[x - 1] == 0 {
            x -= 1;
        }
        if x == 0 {
            break;
        }
        let b = x;
        while x > 0 && row[x - 1] != 0 {
            x -= 1;
        }
        f(x, b);
    }
}

/// The bounding box `(x0, x1, y0, y1)` (ends exclusive) of the foreground,
/// or `None` when there is none; `columns` (`width` bytes) is scratch.
#[inline(always)]
pub fn bounding_box(
    mask: &crate::Mask,
    columns: &mut [u8],
) -> Option<(usize, usize, usize, usize)> {
    let h = mask.height();
    let any = |y: usize| runs(mask.row(y)).next().is_some();
    let y0 = (0..h).find(|&y| any(y))?;
    let y1 = (y0..h).rev().find(|&y| any(y))? + 1;
    columns.fill(0);
    for y in y0..y1 {
        for (c, &m) in columns.iter_mut().zip(mask.row(y)) {
            *c |= m;
        }
    }
    let x0 = columns.iter().position(|&c| c != 0)?;
    let x1 = columns.iter().rposition(|&c| c != 0)? + 1;
    Some((x0, x1, y0, y1))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn finds_every_run_both_ways() {
        let mut seed = 1u64;
        for len in 0..70 {
            for _ in 0..20 {
                let row: Vec<u8> = (0..len)
                    .map(|_| {
                        seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1);
                        ((seed >> 60) < 5) as u8 * ((seed >> 40) as u8 | 1)
                    })
                    .collect();
                let mut want = Vec::new();
                let mut x = 0;
                while x < len {
                    if row[x] != 0 {
                        let a = x;
                        while x < len && row[x] != 0 {
                            x += 1;
                        }
                        want.push((a, x));
                    } else {
                        x += 1;
                    }
                }
                let mut got = Vec::new();
                for_each_run(&row, |a, b| got.push((a, b)));
                assert_eq!(runs(&row).collect::<Vec<_>>(), want, "{row:?}");
                assert_eq!(got, want, "{row:?}");
                let mut rev = Vec::new();
                for_each_run_rev(&row, |a, b| rev.push((a, b)));
                rev.reverse();
                assert_eq!(rev, want, "{row:?}");
            }
        }
    }
}
