//! Digital topology on the square grid: 8-connected foreground, 4-connected
//! background, and outside the image counted as background.
//!
//! Neighbours are numbered clockwise from north: bit 0 = N (−1, 0), 1 = NE,
//! 2 = E, 3 = SE, 4 = S, 5 = SW, 6 = W, 7 = NW. A neighbourhood is the byte
//! whose bit k says whether neighbour k is foreground.

/// (row, column) offsets of the eight neighbours, in bit order.
pub const OFFSETS: [(isize, isize); 8] = [
    (-1, 0),
    (-1, 1),
    (0, 1),
    (1, 1),
    (1, 0),
    (1, -1),
    (0, -1),
    (-1, -1),
];

/// Whether neighbours i and j (bit numbers) touch, under 8- or 4-adjacency.
const fn adjacent(i: usize, j: usize, eight: bool) -> bool {
    let (a, b) = (OFFSETS[i], OFFSETS[j]);
    let dy = (a.0 - b.0).abs();
    let dx = (a.1 - b.1).abs();
    if eight {
        dy <= 1 && dx <= 1 && (dy + dx) > 0
    } else {
        dy + dx == 1
    }
}

/// Number of components of the set `bits` of neighbours under the given
/// adjacency, counting only components that contain one of `seeds`.
const fn components(bits: u8, eight: bool, seeds: u8) -> u32 {
    let mut seen = 0u8;
    let mut count = 0;
    let mut start = 0;
    while start < 8 {
        if bits & (1 << start) != 0 && seen & (1 << start) == 0 {
            // Flood fill from `start`.
            let mut comp = 1u8 << start;
            let mut changed = true;
            while changed {
                changed = false;
                let mut i = 0;
                while i < 8 {
                    if comp & (1 << i) != 0 {
                        let mut j = 0;
                        while j < 8 {
                            if bits & (1 << j) != 0 && comp & (1 << j) == 0 && adjacent(i, j, eight)
                            {
                                comp |= 1 << j;
                                changed = true;
                            }
                            j += 1;
                        }
                    }
                    i += 1;
                }
            }
            seen |= comp;
            if comp & seeds != 0 {
                count += 1;
            }
        }
        start += 1;
    }
    count
}

/// The four 4-neighbours (N, E, S, W).
const FOUR: u8 = 0b0101_0101;

const fn build_simple() -> [bool; 256] {
    let mut t = [false; 256];
    let mut n = 0;
    while n < 256 {
        let fg = n as u8;
        // One 8-component of foreground neighbours, and one 4-component of
        // background neighbours that touches the centre by an edge.
        t[n] = components(fg, true, 0xff) == 1 && components(!fg, false, FOUR) == 1;
        n += 1;
    }
    t
}

/// `SIMPLE[n]`: the centre of neighbourhood n can be removed without
/// changing the topology (no component, hole or cavity created or deleted).
pub static SIMPLE: [bool; 256] = build_simple();

/// Number of foreground neighbours.
#[inline]
pub fn degree(n: u8) -> u32 {
    n.count_ones()
}

/// The neighbourhood of (y, x) in a 0/nonzero image, outside = 0.
pub fn neighbourhood(px: &[u8], w: usize, h: usize, y: usize, x: usize) -> u8 {
    let mut n = 0u8;
    for (k, &(dy, dx)) in OFFSETS.iter().enumerate() {
        let (ny, nx) = (y as isize + dy, x as isize + dx);
        if ny >= 0
            && nx >= 0
            && (ny as usize) < h
            && (nx as usize) < w
            && px[ny as usize * w + nx as usize] != 0
        {
            n |= 1 << k;
        }
    }
    n
}

/// Counts of 8-connected foreground components and of holes (4-connected
/// background components that do not reach the outside).
pub fn components_and_holes(px: &[u8], w: usize, h: usize) -> (usize, usize) {
    let mut label = vec![0u32; w * h];
    let mut stack = Vec::new();
    let mut fg = 0;
    let mut holes = 0;
    for start in 0..w * h {
        if label[start] != 0 {
            continue;
        }
        let is_fg = px[start] != 0;
        let mut touches_border = false;
        label[start] = 1;
        stack.push(start);
        while let Some(i) = stack.pop() {
            let (y, x) = ((i / w) as isize, (i % w) as isize);
            if y == 0 || x == 0 || y == h as isize - 1 || x == w as isize - 1 {
                touches_border = true;
            }
            for (k, &(dy, dx)) in OFFSETS.iter().enumerate() {
                if !is_fg && k % 2 == 1 {
                    continue; // background is 4-connected
                }
                let (ny, nx) = (y + dy, x + dx);
                if ny < 0 || nx < 0 || ny >= h as isize || nx >= w as isize {
                    continue;
                }
                let j = ny as usize * w + nx as usize;
                if label[j] == 0 && (px[j] != 0) == is_fg {
                    label[j] = 1;
                    stack.push(j);
                }
            }
        }
        if is_fg {
            fg += 1;
        } else if !touches_border {
            holes += 1;
        }
    }
    (fg, holes)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn bits(list: &[usize]) -> usize {
        list.iter().fold(0, |a, &k| a | (1 << k))
    }

    #[test]
    fn simple_points_by_hand() {
        assert!(!SIMPLE[0], "isolated point");
        assert!(SIMPLE[bits(&[0])], "end of a line");
        assert!(!SIMPLE[bits(&[0, 4])], "middle of a vertical line");
        assert!(!SIMPLE[bits(&[1, 5])], "middle of a diagonal line");
        assert!(SIMPLE[bits(&[0, 1, 2])], "corner of a square");
        assert!(!SIMPLE[0xff], "interior point: removal makes a hole");
        assert!(SIMPLE[bits(&[0, 1, 2, 3, 4])], "edge of a square");
        assert!(!SIMPLE[bits(&[0, 2, 4, 6])], "centre of a plus");
        assert!(!SIMPLE[bits(&[1, 3])], "joins two diagonal pixels");
        assert!(SIMPLE[bits(&[0, 1])], "N and NE touch");
        assert!(
            !SIMPLE[bits(&[0, 1, 2, 3, 4, 5, 6])],
            "one missing corner: NW background touches only diagonally"
        );
    }

    #[test]
    fn counts_components_and_holes() {
        #[rustfmt::skip]
        let ring = [
            1, 1, 1, 0, 0,
            1, 0, 1, 0, 1,
            1, 1, 1, 0, 0,
        ];
        assert_eq!(components_and_holes(&ring, 5, 3), (2, 1));
        // A diagonal gap does not connect the inside to the outside.
        #[rustfmt::skip]
        let diag = [
            0, 1, 0,
            1, 0, 1,
            0, 1, 0,
        ];
        assert_eq!(components_and_holes(&diag, 3, 3), (1, 1));
    }
}
