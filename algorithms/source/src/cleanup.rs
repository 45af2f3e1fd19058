//! Binary clean-up of a silhouette: closing then opening by a square, a
//! median (majority) over a square, holes below an area filled,
//! components below an area removed (or all but the largest), pixels of
//! an ignore mask cleared. Masks are packed `width × height`, 1 =
//! foreground. Every buffer is made by [`Cleaner::new`];
//! [`Cleaner::apply`] allocates nothing.

/// Which foreground components survive.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "lowercase")]
pub enum Keep {
    /// Every component of at least `min_area` pixels.
    #[default]
    All,
    /// The largest component alone (if it has `min_area` pixels).
    Largest,
}

/// The largest median radius: a window's count fits in a byte.
pub const MAX_MEDIAN_RADIUS: u32 = 7;

/// What to clean, in pixels.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Cleanup {
    /// Opening (erosion then dilation) by a (2r+1)² square: removes specks
    /// and hairs thinner than 2r+1.
    pub open_radius: u32,
    /// Closing (dilation then erosion): bridges gaps narrower than 2r+1.
    pub close_radius: u32,
    /// Median (a pixel is foreground where most of its (2r+1)² square
    /// is), after the opening: smooths the outline, its one-pixel ledges
    /// and notches, without moving a straight edge. At most
    /// [`MAX_MEDIAN_RADIUS`].
    pub median_radius: u32,
    /// Background components enclosed by the foreground (4-connected, not
    /// touching the frame's border) of at most this area become foreground.
    pub max_hole_area: u32,
    /// Foreground components (8-connected) below this area are removed.
    pub min_area: u32,
    pub keep: Keep,
}

impl Cleanup {
    /// Nothing to do.
    pub fn is_identity(&self) -> bool {
        self.open_radius == 0
            && self.close_radius == 0
            && self.median_radius == 0
            && self.max_hole_area == 0
            && self.min_area <= 1
            && self.keep == Keep::All
    }
}

/// What one clean-up did.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Cleaned {
    pub holes_filled: u32,
    pub components_removed: u32,
    /// Foreground pixels left.
    pub foreground: usize,
}

/// A rectangle of pixels, [x0, x1) × [y0, y1).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Rect {
    x0: usize,
    y0: usize,
    x1: usize,
    y1: usize,
}

impl Rect {
    fn is_empty(&self) -> bool {
        self.x0 >= self.x1 || self.y0 >= self.y1
    }

    /// Grown by `r` on every side, inside `w × h`.
    fn grown(&self, r: usize, w: usize, h: usize) -> Rect {
        Rect {
            x0: self.x0.saturating_sub(r),
            y0: self.y0.saturating_sub(r),
            x1: (self.x1 + r).min(w),
            y1: (self.y1 + r).min(h),
        }
    }
}

/// A run of equal pixels in a row, [x0, x1).
#[derive(Debug, Clone, Copy)]
struct Run {
    y: u32,
    x0: u32,
    x1: u32,
}

/// The first x ≥ `x` where `row[x] != value` (`row.len()` if none), 8
/// pixels at a time over long runs (pixels are 0 or 1).
fn run_end(row: &[u8], mut x: usize, value: u8) -> usize {
    let word = u64::from_ne_bytes([value; 8]);
    while x + 8 <= row.len() && u64::from_ne_bytes(row[x..x + 8].try_into().unwrap()) == word {
        x += 8;
    }
    while x < row.len() && row[x] == value {
        x += 1;
    }
    x
}

/// Each row of `mask` inside `region` (rows `w` apart) combined by `op`
/// with itself shifted by 1..=r either way, clipped to the region, into
/// the same pixels of `tmp`: the first, separable half of a window
/// operation, whole slices at a time.
fn row_windows(
    mask: &[u8],
    tmp: &mut [u8],
    w: usize,
    region: Rect,
    r: usize,
    op: impl Fn(&mut [u8], &[u8]),
) {
    let Rect { x0, y0, x1, y1 } = region;
    let n = x1 - x0;
    for y in y0..y1 {
        let row = &mask[y * w + x0..][..n];
        let t = &mut tmp[y * w + x0..][..n];
        t.copy_from_slice(row);
        for d in 1..=r.min(n.saturating_sub(1)) {
            op(&mut t[..n - d], &row[d..]);
            op(&mut t[d..], &row[..n - d]);
        }
    }
}

/// The clean-up of one frame size, with its scratch buffers.
pub struct Cleaner {
    pub cleanup: Cleanup,
    width: usize,
    height: usize,
    /// Nonzero where pixels are ignored (always background).
    ignore: Option<Vec<u8>>,
    tmp: Vec<u8>,
    /// One row of window counts, for the median.
    counts: Vec<u8>,
    /// By column: half the median window's area inside the frame, for
    /// windows of `limits_rows` rows (a foreground pixel has more).
    limits: Vec<u8>,
    limits_rows: usize,
    runs: Vec<Run>,
    parent: Vec<u32>,
    areas: Vec<u32>,
    border: Vec<bool>,
    row_start: Vec<u32>,
}

impl Cleaner {
    /// `ignore`, when given, is `width × height`, nonzero = ignored.
    pub fn new(cleanup: Cleanup, width: usize, height: usize, ignore: Option<Vec<u8>>) -> Self {
        assert!(ignore.as_ref().is_none_or(|m| m.len() == width * height));
        let n = width * height;
        let labelled =
            cleanup.max_hole_area > 0 || cleanup.min_area > 1 || cleanup.keep != Keep::All;
        assert!(cleanup.median_radius <= MAX_MEDIAN_RADIUS);
        let morph =
            cleanup.open_radius > 0 || cleanup.close_radius > 0 || cleanup.median_radius > 0;
        // At most one run per two pixels of a row, rounded up.
        let runs = if labelled {
            height * width.div_ceil(2)
        } else {
            0
        };
        // Every buffer written once now, so that its pages are there
        // before the first frame (not faulted in on the hot path).
        let touched = |len: usize| -> Vec<u32> {
            let mut v = vec![1u32; len];
            v.clear();
            v
        };
        let mut run_buf = vec![Run { y: 1, x0: 1, x1: 1 }; runs];
        run_buf.clear();
        let mut border = vec![true; runs];
        border.clear();
        Cleaner {
            cleanup,
            width,
            height,
            ignore,
            tmp: vec![1; if morph { n } else { 0 }],
            counts: vec![1; if cleanup.median_radius > 0 { width } else { 0 }],
            limits: vec![0; if cleanup.median_radius > 0 { width } else { 0 }],
            limits_rows: 0,
            runs: run_buf,
            parent: touched(runs),
            areas: touched(runs),
            border,
            row_start: touched(if labelled { height + 1 } else { 0 }),
        }
    }

    /// The bounding box of the foreground (empty if none).
    fn bbox(&self, mask: &[u8]) -> Rect {
        let (w, h) = (self.width, self.height);
        let mut b = Rect {
            x0: w,
            y0: h,
            x1: 0,
            y1: 0,
        };
        for (y, row) in mask.chunks_exact(w).enumerate().take(h) {
            let first = run_end(row, 0, 0);
            if first == w {
                continue;
            }
            let last = w - row.iter().rev().position(|&v| v != 0).unwrap_or(0);
            b.x0 = b.x0.min(first);
            b.x1 = b.x1.max(last);
            b.y0 = b.y0.min(y);
            b.y1 = y + 1;
        }
        b
    }

    fn clear_ignored(&self, mask: &mut [u8]) {
        if let Some(ignore) = &self.ignore {
            for (m, &i) in mask.iter_mut().zip(ignore) {
                *m &= (i == 0) as u8;
            }
        }
    }

    /// Cleans `mask` (`width × height`) in place.
    pub fn apply(&mut self, mask: &mut [u8]) -> Cleaned {
        let (w, h) = (self.width, self.height);
        let mask = &mut mask[..w * h];
        let mut out = Cleaned::default();
        self.clear_ignored(mask);
        let c = self.cleanup;
        let mut bbox = self.bbox(mask);
        // Closing first, so that a subject seen in parts (a textured
        // cloth, some of it like the background) is joined before the
        // opening removes what is thin.
        if c.close_radius > 0 && !bbox.is_empty() {
            let r = c.close_radius as usize;
            bbox = bbox.grown(r, w, h);
            self.morph(mask, bbox, r, true);
            self.morph(mask, bbox, r, false);
            // A closing may bridge into ignored pixels.
            self.clear_ignored(mask);
        }
        if c.open_radius > 0 && !bbox.is_empty() {
            let r = c.open_radius as usize;
            bbox = bbox.grown(r, w, h);
            self.morph(mask, bbox, r, false);
            self.morph(mask, bbox, r, true);
        }
        if c.median_radius > 0 && !bbox.is_empty() {
            let r = c.median_radius as usize;
            bbox = bbox.grown(r, w, h);
            self.median(mask, bbox, r);
        }
        if !bbox.is_empty() && c.max_hole_area > 0 {
            // Outside the foreground's box, the background is one
            // component that reaches the border: holes are inside it.
            out.holes_filled =
                self.fill_holes(mask, self.bbox(mask).grown(1, w, h), c.max_hole_area);
        }
        if !bbox.is_empty() && (c.min_area > 1 || c.keep == Keep::Largest) {
            out.components_removed = self.remove_small(mask, self.bbox(mask), c.min_area, c.keep);
        }
        out.foreground = mask.iter().map(|&v| v as usize).sum();
        out
    }

    /// Dilation (`grow`) or erosion of `mask` by a (2r+1)² square, inside
    /// `region`, the window clipped to the region. The region must hold
    /// every foreground pixel grown by r (or reach the frame's edge), so
    /// that clipping at it is clipping at the frame. Separable: an OR
    /// (AND) of the row shifted by -r..=r into `tmp`, then of the rows
    /// y-r..=y+r back into `mask`, whole slices at a time.
    fn morph(&mut self, mask: &mut [u8], region: Rect, r: usize, grow: bool) {
        let w = self.width;
        let Rect { x0, y0, x1, y1 } = region;
        let n = x1 - x0;
        let op = |a: &mut [u8], b: &[u8]| {
            if grow {
                a.iter_mut().zip(b).for_each(|(a, &b)| *a |= b);
            } else {
                a.iter_mut().zip(b).for_each(|(a, &b)| *a &= b);
            }
        };
        row_windows(mask, &mut self.tmp, w, region, r, op);
        for y in y0..y1 {
            let m = &mut mask[y * w + x0..][..n];
            m.copy_from_slice(&self.tmp[y * w + x0..][..n]);
            for yy in y.saturating_sub(r).max(y0)..(y + r + 1).min(y1) {
                if yy != y {
                    op(m, &self.tmp[yy * w + x0..][..n]);
                }
            }
        }
    }

    /// The median of `mask` over a (2r+1)² square inside `region` (which
    /// must hold every foreground pixel grown by r, or reach the frame's
    /// edge): foreground where more than half of the window, clipped to
    /// the frame, is (so that a subject cut by the frame's edge keeps its
    /// corners there). Separable counts: each row's window sums into
    /// `tmp`, then each column's into `counts`, whole slices at a time.
    fn median(&mut self, mask: &mut [u8], region: Rect, r: usize) {
        let w = self.width;
        let Rect { x0, y0, x1, y1 } = region;
        let n = x1 - x0;
        let add = |a: &mut [u8], b: &[u8]| a.iter_mut().zip(b).for_each(|(a, &b)| *a += b);
        row_windows(mask, &mut self.tmp, w, region, r, add);
        let h = self.height;
        for y in y0..y1 {
            let counts = &mut self.counts[..n];
            counts.copy_from_slice(&self.tmp[y * w + x0..][..n]);
            for yy in y.saturating_sub(r).max(y0)..(y + r + 1).min(y1) {
                if yy != y {
                    add(counts, &self.tmp[yy * w + x0..][..n]);
                }
            }
            // The window's rows inside the frame: all but near its top
            // and bottom.
            let rows = (y + r).min(h - 1) + 1 - y.saturating_sub(r);
            if rows != self.limits_rows {
                self.limits_rows = rows;
                for (x, l) in self.limits.iter_mut().enumerate() {
                    let cols = (x + r).min(w - 1) + 1 - x.saturating_sub(r);
                    *l = (cols * rows / 2) as u8;
                }
            }
            let m = &mut mask[y * w + x0..][..n];
            for ((m, &c), &l) in m.iter_mut().zip(counts.iter()).zip(&self.limits[x0..x1]) {
                *m = (c > l) as u8;
            }
        }
    }

    /// The components of pixels equal to `value` inside `region` (8-
    /// connected when `eight`, else 4), as runs with a union-find over
    /// the runs of adjacent rows: `parent` (roots), `areas[root]`, and
    /// `border[root]` when it touches the region's edge.
    fn label(&mut self, mask: &[u8], region: Rect, value: u8, eight: bool) {
        let w = self.width;
        let Rect { x0, y0, x1, y1 } = region;
        let (runs, parent) = (&mut self.runs, &mut self.parent);
        runs.clear();
        parent.clear();
        self.row_start.clear();
        for y in y0..y1 {
            self.row_start.push(runs.len() as u32);
            let row = &mask[y * w..][..x1];
            let mut x = x0;
            while x < x1 {
                x = run_end(row, x, value ^ 1);
                if x == x1 {
                    break;
                }
                let start = x;
                x = run_end(row, x, value);
                runs.push(Run {
                    y: y as u32,
                    x0: start as u32,
                    x1: x as u32,
                });
            }
        }
        self.row_start.push(runs.len() as u32);
        parent.extend(0..runs.len() as u32);
        fn find(parent: &mut [u32], mut i: u32) -> u32 {
            while parent[i as usize] != i {
                let p = parent[parent[i as usize] as usize];
                parent[i as usize] = p;
                i = p;
            }
            i
        }
        let slack = eight as u32;
        for y in 1..self.row_start.len() - 1 {
            let (mut i, mut j) = (self.row_start[y - 1], self.row_start[y]);
            let (ie, je) = (self.row_start[y], self.row_start[y + 1]);
            while i < ie && j < je {
                let (a, b) = (runs[i as usize], runs[j as usize]);
                if a.x0 < b.x1 + slack && b.x0 < a.x1 + slack {
                    let (ra, rb) = (find(parent, i), find(parent, j));
                    if ra != rb {
                        parent[ra.max(rb) as usize] = ra.min(rb);
                    }
                }
                if a.x1 < b.x1 { i += 1 } else { j += 1 }
            }
        }
        let (areas, border) = (&mut self.areas, &mut self.border);
        areas.clear();
        areas.resize(runs.len(), 0);
        border.clear();
        border.resize(runs.len(), false);
        for k in 0..runs.len() {
            let root = find(parent, k as u32) as usize;
            parent[k] = root as u32;
            let Run { y, x0: a, x1: b } = runs[k];
            areas[root] += b - a;
            border[root] |=
                y as usize == y0 || y as usize + 1 == y1 || a as usize == x0 || b as usize == x1;
        }
    }

    fn fill_holes(&mut self, mask: &mut [u8], region: Rect, max_area: u32) -> u32 {
        self.label(mask, region, 0, false);
        let w = self.width;
        let mut filled = 0;
        for k in 0..self.runs.len() {
            let root = self.parent[k] as usize;
            if self.border[root] || self.areas[root] > max_area {
                continue;
            }
            filled += (root == k) as u32;
            let Run { y, x0, x1 } = self.runs[k];
            mask[y as usize * w + x0 as usize..y as usize * w + x1 as usize].fill(1);
        }
        filled
    }

    fn remove_small(&mut self, mask: &mut [u8], region: Rect, min_area: u32, keep: Keep) -> u32 {
        self.label(mask, region, 1, true);
        let w = self.width;
        let roots = || (0..self.runs.len()).filter(|&k| self.parent[k] as usize == k);
        let largest = roots().max_by_key(|&k| self.areas[k]).unwrap_or(0);
        let gone = |k: usize| self.areas[k] < min_area || (keep == Keep::Largest && k != largest);
        let removed = roots().filter(|&k| gone(k)).count() as u32;
        for k in 0..self.runs.len() {
            if gone(self.parent[k] as usize) {
                let Run { y, x0, x1 } = self.runs[k];
                mask[y as usize * w + x0 as usize..y as usize * w + x1 as usize].fill(0);
            }
        }
        removed
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use proptest::prelude::*;

    /// The slow reference: each output pixel from its clipped window.
    fn morph_ref(mask: &[u8], w: usize, h: usize, r: usize, grow: bool) -> Vec<u8> {
        let mut out = vec![0; w * h];
        for y in 0..h {
            for x in 0..w {
                let mut any = false;
                let mut all = true;
                for wy in y.saturating_sub(r)..=(y + r).min(h - 1) {
                    for wx in x.saturating_sub(r)..=(x + r).min(w - 1) {
                        any |= mask[wy * w + wx] == 1;
                        all &= mask[wy * w + wx] == 1;
                    }
                }
                out[y * w + x] = if grow { any } else { all } as u8;
            }
        }
        out
    }

    /// The slow reference median: each pixel the majority of its window
    /// clipped to the frame.
    fn median_ref(mask: &[u8], w: usize, h: usize, r: usize) -> Vec<u8> {
        let mut out = vec![0; w * h];
        for y in 0..h {
            for x in 0..w {
                let (mut count, mut area) = (0, 0);
                for wy in y.saturating_sub(r)..=(y + r).min(h - 1) {
                    for wx in x.saturating_sub(r)..=(x + r).min(w - 1) {
                        count += mask[wy * w + wx] as usize;
                        area += 1;
                    }
                }
                out[y * w + x] = (2 * count > area) as u8;
            }
        }
        out
    }

    /// The slow reference labelling: a flood fill from every pixel equal
    /// to `value`; labels (0: other pixels), areas and whether each
    /// component touches the frame's border, by label.
    pub(crate) fn label_ref(
        mask: &[u8],
        w: usize,
        h: usize,
        value: u8,
        eight: bool,
    ) -> (Vec<usize>, Vec<u32>, Vec<bool>) {
        let (mut labels, mut areas, mut border) = (vec![0; w * h], vec![0], vec![false]);
        for start in 0..w * h {
            if mask[start] != value || labels[start] != 0 {
                continue;
            }
            let l = areas.len();
            areas.push(0);
            border.push(false);
            labels[start] = l;
            let mut stack = vec![start];
            while let Some(p) = stack.pop() {
                let (x, y) = (p % w, p / w);
                areas[l] += 1;
                border[l] |= x == 0 || y == 0 || x == w - 1 || y == h - 1;
                for (dx, dy) in [
                    (-1, -1),
                    (0, -1),
                    (1, -1),
                    (-1, 0),
                    (1, 0),
                    (-1, 1),
                    (0, 1),
                    (1, 1),
                ] {
                    if !eight && dx != 0 && dy != 0 {
                        continue;
                    }
                    let (nx, ny) = (x as isize + dx, y as isize + dy);
                    if nx < 0 || ny < 0 || nx >= w as isize || ny >= h as isize {
                        continue;
                    }
                    let q = ny as usize * w + nx as usize;
                    if mask[q] == value && labels[q] == 0 {
                        labels[q] = l;
                        stack.push(q);
                    }
                }
            }
        }
        (labels, areas, border)
    }

    fn mask_strategy() -> impl Strategy<Value = (usize, usize, Vec<u8>)> {
        (1usize..24, 1usize..24)
            .prop_flat_map(|(w, h)| (Just(w), Just(h), proptest::collection::vec(0u8..2, w * h)))
    }

    proptest! {
        #[test]
        fn erosion_and_dilation_match_the_reference((w, h, mask) in mask_strategy(), r in 1usize..4) {
            let c = Cleanup { open_radius: 1, ..Cleanup::default() };
            let mut cl = Cleaner::new(c, w, h, None);
            let bbox = cl.bbox(&mask);
            for grow in [false, true] {
                let want = morph_ref(&mask, w, h, r, grow);
                // Over the whole frame, and over the foreground's box
                // (grown by r for a dilation), as `apply` does.
                let whole = Rect { x0: 0, y0: 0, x1: w, y1: h };
                let boxed = bbox.grown(r, w, h);
                for region in [whole, boxed] {
                    let mut m = mask.clone();
                    if !region.is_empty() {
                        cl.morph(&mut m, region, r, grow);
                    }
                    prop_assert_eq!(&m, &want, "grow {} region {:?}", grow, region);
                }
            }
        }

        #[test]
        fn the_median_matches_the_reference((w, h, mask) in mask_strategy(), r in 1usize..8) {
            let c = Cleanup { median_radius: r as u32, ..Cleanup::default() };
            let mut cl = Cleaner::new(c, w, h, None);
            let want = median_ref(&mask, w, h, r);
            let whole = Rect { x0: 0, y0: 0, x1: w, y1: h };
            for region in [whole, cl.bbox(&mask).grown(r, w, h)] {
                let mut m = mask.clone();
                if !region.is_empty() {
                    cl.median(&mut m, region, r);
                }
                prop_assert_eq!(&m, &want, "region {:?}", region);
            }
        }

        #[test]
        fn components_left_are_all_large_and_holes_left_are_all_large(
            (w, h, mask) in mask_strategy(), min_area in 1u32..6, max_hole in 1u32..6,
        ) {
            let c = Cleanup { min_area, max_hole_area: max_hole, ..Cleanup::default() };
            let mut cl = Cleaner::new(c, w, h, None);
            let mut m = mask.clone();
            let done = cl.apply(&mut m);
            prop_assert_eq!(done.foreground, m.iter().filter(|&&v| v == 1).count());
            // The reference, by a flood fill of every pixel: first the
            // holes, then the small components.
            let mut want = mask.clone();
            let (labels, areas, border) = label_ref(&want, w, h, 0, false);
            let mut holes = 0;
            for (l, &a) in areas.iter().enumerate().skip(1) {
                holes += (!border[l] && a <= max_hole) as u32;
            }
            for p in 0..w * h {
                let l = labels[p];
                if l != 0 && !border[l] && areas[l] <= max_hole {
                    want[p] = 1;
                }
            }
            let (labels, areas, _) = label_ref(&want, w, h, 1, true);
            let small = areas.iter().skip(1).filter(|&&a| a < min_area).count() as u32;
            for p in 0..w * h {
                if labels[p] != 0 && areas[labels[p]] < min_area {
                    want[p] = 0;
                }
            }
            prop_assert_eq!(&m, &want);
            prop_assert_eq!((done.holes_filled, done.components_removed), (holes, small));
        }
    }

    /// What the median is for: a segmented outline's one-pixel ledges
    /// and notches (cloth that looks like the background at the edge)
    /// go, and the straight edge under them stays where it was; a bar
    /// as wide as the window keeps its width.
    #[test]
    fn the_median_smooths_ledges_and_notches_off_a_straight_edge() {
        let (w, h) = (64, 48);
        let edge = 30;
        let straight: Vec<u8> = (0..w * h).map(|i| (i % w < edge) as u8).collect();
        let mut ragged = straight.clone();
        for y in (2..h - 2).step_by(5) {
            ragged[y * w + edge] = 1; // a ledge
            ragged[(y + 2) * w + edge - 1] = 0; // a notch
        }
        let c = Cleanup {
            median_radius: 3,
            ..Cleanup::default()
        };
        let mut cl = Cleaner::new(c, w, h, None);
        let mut m = ragged.clone();
        cl.apply(&mut m);
        assert_eq!(m, straight);
        // A vertical bar 7 px wide, away from the edges, keeps its width.
        let bar: Vec<u8> = (0..w * h)
            .map(|i| ((40..47).contains(&(i % w)) && (4..44).contains(&(i / w))) as u8)
            .collect();
        let mut m = bar.clone();
        cl.apply(&mut m);
        let row = |m: &[u8], y: usize| m[y * w..][..w].iter().filter(|&&v| v != 0).count();
        assert_eq!(row(&m, 24), 7);
    }

    #[test]
    fn a_ring_gets_its_hole_filled_and_specks_go() {
        let (w, h) = (12, 9);
        let mut m = vec![0u8; w * h];
        // A 5×5 ring with a 3×3 hole at (1..6, 1..6); a speck at (9, 7).
        for y in 1..6 {
            for x in 1..6 {
                m[y * w + x] = (x == 1 || x == 5 || y == 1 || y == 5) as u8;
            }
        }
        m[7 * w + 9] = 1;
        let c = Cleanup {
            max_hole_area: 9,
            min_area: 2,
            ..Cleanup::default()
        };
        let done = Cleaner::new(c, w, h, None).apply(&mut m);
        assert_eq!(
            done,
            Cleaned {
                holes_filled: 1,
                components_removed: 1,
                foreground: 25
            }
        );
        assert_eq!(m[3 * w + 3], 1);
        assert_eq!(m[7 * w + 9], 0);
        // A hole larger than the limit stays.
        let mut m2 = vec![0u8; w * h];
        for y in 1..6 {
            for x in 1..6 {
                m2[y * w + x] = (x == 1 || x == 5 || y == 1 || y == 5) as u8;
            }
        }
        let c = Cleanup {
            max_hole_area: 8,
            ..Cleanup::default()
        };
        assert_eq!(Cleaner::new(c, w, h, None).apply(&mut m2).holes_filled, 0);
        assert_eq!(m2[3 * w + 3], 0);
    }

    #[test]
    fn keep_largest_and_the_ignore_mask() {
        let (w, h) = (10, 4);
        let mut m = vec![0u8; w * h];
        m[0] = 1; // 1 px
        for x in 4..9 {
            m[2 * w + x] = 1; // 5 px
        }
        m[w + 2] = 1;
        m[w + 3] = 1; // 2 px, not touching the 5 (gap at row 1/2? (3,1)-(4,2) touch diagonally)
        let c = Cleanup {
            keep: Keep::Largest,
            ..Cleanup::default()
        };
        let done = Cleaner::new(c, w, h, None).apply(&mut m);
        // (3,1) and (4,2) are 8-neighbours: one component of 7, the speck goes.
        assert_eq!(done.components_removed, 1);
        assert_eq!(done.foreground, 7);
        let mut ignore = vec![0u8; w * h];
        ignore[2 * w + 8] = 255;
        let mut m3 = m.clone();
        let done = Cleaner::new(Cleanup::default(), w, h, Some(ignore)).apply(&mut m3);
        assert_eq!(done.foreground, 6);
        assert_eq!(m3[2 * w + 8], 0);
    }
}
