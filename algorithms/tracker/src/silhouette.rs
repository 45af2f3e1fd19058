//! The silhouette term: the model's capsules fitted to the outline of the
//! frame's silhouette, read from its distance map.
//!
//! The skeleton shows a limb only where the limb shows apart: where a
//! forearm lies over the torso or two legs touch, the skeleton has one
//! branch for both, and a fit to it alone pulls both limbs onto it. The
//! outline still shows them: the outer edge of two legs closed together is
//! one leg's edge on each side. This term is data to model, as in
//! articulated ICP: every sampled outline pixel `b` is explained by the
//! capsule whose surface is nearest (the smallest `|b − axis| − ρ`, with
//! `ρ` the capsule's radius less the pixel's own depth `D(b)`), and pulls
//! that capsule's axis point nearest to it to the distance `ρ`, along the
//! line from `b` (a line target: the axis point slides along the limb).
//! An outline pixel inside another capsule's reach (the torso's edge,
//! under a forearm lying over it) is explained by the capsule it touches,
//! so a limb inside the silhouette is free there and pulled only where its
//! own outline shows.
//!
//! The capsules' radii are not the model's: they are measured on the
//! distance map, per link, as the depth of its axis (the median over the
//! bone's sample points) after every tracked frame, followed slowly and never from a frame where the axis
//! lies deeper than 1.3× the radius (a limb over the torso or against
//! another) or shallower than 1/1.3 of it (a limb leaving the frame).
//!
//! [`Outline::extract`] samples the outline: the foreground pixels next to
//! the background (`0 < D < 1.5`), inside a box, at most `capacity` of
//! them evenly spread in raster order. Nothing is allocated per frame.

use glam::DVec2;
use skelstream_model::Model;
use skelstream_model::kinematics::{Frame, Point, point, turn};

use crate::Target;

/// A frame's distance map as the tracker reads it: `width × height`
/// distances to the background, 0 on the background.
#[derive(Clone, Copy, Debug)]
pub struct Map<'a> {
    pub data: &'a [f32],
    pub width: usize,
    pub height: usize,
}

impl<'a> Map<'a> {
    /// `None` when `data` does not hold `width × height` distances.
    pub fn new(data: &'a [f32], width: usize, height: usize) -> Option<Self> {
        (width.checked_mul(height) == Some(data.len())).then_some(Map {
            data,
            width,
            height,
        })
    }

    /// The distance at `p`, bilinear between the four pixels around it
    /// (0 outside the map).
    pub fn at(&self, p: DVec2) -> f64 {
        if !(p.x >= 0.0 && p.y >= 0.0) {
            return 0.0;
        }
        let (x0, y0) = (p.x.floor() as usize, p.y.floor() as usize);
        if x0 + 1 >= self.width || y0 + 1 >= self.height {
            return 0.0;
        }
        let (fx, fy) = (p.x - x0 as f64, p.y - y0 as f64);
        let i = y0 * self.width + x0;
        let d = |k: usize| self.data[k] as f64;
        let top = d(i) * (1.0 - fx) + d(i + 1) * fx;
        let bottom = d(i + self.width) * (1.0 - fx) + d(i + self.width + 1) * fx;
        top * (1.0 - fy) + bottom * fy
    }
}

/// One outline pixel: its centre and its distance to the background.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sample {
    pub position: DVec2,
    pub depth: f64,
}

/// The sampled outline of a frame's silhouette, in a reused buffer.
#[derive(Debug)]
pub struct Outline {
    pub samples: Vec<Sample>,
    capacity: usize,
}

impl Outline {
    /// At most `capacity` samples per frame (at least 1).
    pub fn new(capacity: usize) -> Self {
        let capacity = capacity.max(1);
        Outline {
            // Room for twice the capacity: the buffer is thinned by half
            // each time it fills.
            samples: Vec::with_capacity(2 * capacity),
            capacity,
        }
    }

    /// The outline pixels of `map` inside the box `[x0, x1) × [y0, y1)`
    /// (clipped to the map), every `stride`-th in raster order, the stride
    /// the smallest power of two that keeps at most `capacity` of them.
    pub fn extract(&mut self, map: &Map, (x0, y0): (usize, usize), (x1, y1): (usize, usize)) {
        self.samples.clear();
        let (x1, y1) = (x1.min(map.width), y1.min(map.height));
        let (mut stride, mut seen) = (1usize, 0usize);
        for y in y0..y1 {
            let row = &map.data[y * map.width..(y + 1) * map.width];
            for (x, &d) in row.iter().enumerate().take(x1).skip(x0) {
                if !(d > 0.0 && d < 1.5) {
                    continue;
                }
                if seen % stride == 0 {
                    if self.samples.len() == 2 * self.capacity {
                        // Full: keep every other sample and double the
                        // stride, so that the samples stay evenly spread.
                        let mut k = 0;
                        for i in (0..self.samples.len()).step_by(2) {
                            self.samples[k] = self.samples[i];
                            k += 1;
                        }
                        self.samples.truncate(k);
                        stride *= 2;
                    }
                    if seen % stride == 0 {
                        self.samples.push(Sample {
                            position: DVec2::new(x as f64, y as f64),
                            depth: d as f64,
                        });
                    }
                }
                seen += 1;
            }
        }
        if self.samples.len() > self.capacity {
            let mut k = 0;
            for i in (0..self.samples.len()).step_by(2) {
                self.samples[k] = self.samples[i];
                k += 1;
            }
            self.samples.truncate(k);
        }
    }
}

/// The links drawn as capsules: those at least a pixel long.
fn drawn(model: &Model, joint: usize) -> bool {
    model.joints[joint].link.length() >= 1.0
}

/// The axis of joint `i`'s link at `frames`: its start and its end.
fn axis(model: &Model, frames: &[Frame], i: usize) -> (DVec2, DVec2) {
    let f = &frames[i];
    (f.origin - turn(model.joints[i].link, f.turn), f.origin)
}

/// The capsules' radii, measured on the distance maps (see the module).
#[derive(Clone, Debug)]
pub struct Widths {
    /// Per joint: the depth of its link's axis (0: not measured yet).
    pub radii: Vec<f64>,
    /// Per joint: clean readings outside the band in a row.
    outside: Vec<u8>,
    depths: [f64; BONE.len()],
}

/// Where a bone's depth is read, in thousandths of its link.
const BONE: [u16; 3] = [250, 500, 750];
/// How fast a radius follows its measurements (share of the difference
/// per frame).
const FOLLOW: f64 = 0.3;
/// A measurement above this many times the radius is a limb in contact
/// (its axis inside another limb), not its width.
const CONTACT: f64 = 1.3;
/// Clean readings outside the band, in a row, that make a radius start
/// again from its reading (one taken wrong, from a wrong pose, is not
/// kept for ever).
const RESTART: u8 = 5;

impl Widths {
    pub fn new(model: &Model) -> Self {
        Widths {
            radii: vec![0.0; model.joints.len()],
            outside: vec![0; model.joints.len()],
            depths: [0.0; BONE.len()],
        }
    }

    /// Takes `other`'s radii (of the same model), in place.
    pub fn copy_from(&mut self, other: &Widths) {
        self.radii.copy_from_slice(&other.radii);
        self.outside.copy_from_slice(&other.outside);
    }

    /// Forgets the radii (a new subject, a loss of long standing).
    pub fn reset(&mut self) {
        self.radii.iter_mut().for_each(|r| *r = 0.0);
        self.outside.iter_mut().for_each(|o| *o = 0);
    }

    /// Measures every drawn link at the pose of `frames` (a tracked one):
    /// the median depth of the bone's sample points that are clean (no
    /// other capsule within reach of their disc: a limb against another,
    /// or over the torso, reads deeper there), taken when within
    /// `CONTACT`× the radius and above its inverse, or after `RESTART`
    /// clean readings in a row outside that band. (The ridge of the map
    /// across the bone, read to be robust to a pose off the axis, was
    /// tried: it reads limbs in partial contact fatter, and the stick
    /// figure tracked worse, 1.23° against 0.93°.)
    pub fn update(&mut self, model: &Model, frames: &[Frame], map: &Map) {
        for joint in 0..self.radii.len() {
            if !drawn(model, joint) {
                continue;
            }
            let r = self.radii[joint];
            let mut n = 0;
            for permille in BONE {
                let p = point(model, frames, Point::Along { joint, permille }).0;
                // Another capsule reaches the disc of radius `r` (or 1.3×
                // a first guess) around p: not this limb's width alone.
                let reach = if r > 0.0 { r * CONTACT } else { map.at(p) };
                let clean = (0..self.radii.len()).all(|other| {
                    if other == joint || !drawn(model, other) {
                        return true;
                    }
                    let ro = if self.radii[other] > 0.0 {
                        self.radii[other]
                    } else {
                        reach
                    };
                    let (a, b) = axis(model, frames, other);
                    on_segment(a, b, p).1 - ro > reach
                });
                if clean {
                    self.depths[n] = map.at(p);
                    n += 1;
                }
            }
            if n == 0 {
                continue;
            }
            let depths = &mut self.depths[..n];
            depths.sort_by(f64::total_cmp);
            let m = depths[n / 2];
            if m <= 0.0 {
                continue; // the bone is off the silhouette: no width to read
            }
            let r = &mut self.radii[joint];
            if *r == 0.0 {
                *r = m;
            } else if m <= CONTACT * *r && m * CONTACT >= *r {
                *r += FOLLOW * (m - *r);
                self.outside[joint] = 0;
            } else {
                self.outside[joint] += 1;
                if self.outside[joint] >= RESTART {
                    *r = m;
                    self.outside[joint] = 0;
                }
            }
        }
    }
}

/// The nearest point to `p` on the segment `a b`: its parameter in [0, 1]
/// and its distance.
fn on_segment(a: DVec2, b: DVec2, p: DVec2) -> (f64, f64) {
    let d = b - a;
    let len2 = d.length_squared();
    let t = if len2 > 0.0 {
        ((p - a).dot(d) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (t, (p - (a + d * t)).length())
}

/// The capsule explaining outline sample `s` at `frames`: the drawn link
/// whose surface is nearest, its axis point's parameter, the distance
/// from `s` to the axis, and the surface distance (`|s − axis| − ρ`).
pub fn explain(
    model: &Model,
    frames: &[Frame],
    radii: &[f64],
    s: &Sample,
) -> Option<(usize, f64, f64, f64)> {
    let mut best: Option<(usize, f64, f64, f64)> = None;
    for (i, &r) in radii.iter().enumerate() {
        if r <= 0.0 || !drawn(model, i) {
            continue;
        }
        let (a, b) = axis(model, frames, i);
        let (t, dist) = on_segment(a, b, s.position);
        let surface = dist - (r - s.depth);
        if best.is_none_or(|(_, _, _, g)| surface < g) {
            best = Some((i, t, dist, surface));
        }
    }
    best
}

/// The line targets of the outline at `frames` into `out`: per sample, its
/// capsule's axis point held at `ρ` from it, when its surface distance is
/// within `gate` (a sample further from every capsule is clutter, or a
/// limb the model has lost: the re-initialisation's business).
pub fn targets(
    model: &Model,
    frames: &[Frame],
    radii: &[f64],
    outline: &Outline,
    (weight, gate): (f64, f64),
    out: &mut Vec<Target>,
) {
    for s in &outline.samples {
        let Some((joint, t, dist, surface)) = explain(model, frames, radii, s) else {
            return;
        };
        if surface.abs() > gate || dist < 1e-6 {
            continue;
        }
        let permille = (t * 1000.0).round() as u16;
        let at = Point::Along { joint, permille };
        // The axis point as the target sees it (its parameter rounded).
        let q = point(model, frames, at).0;
        let Some(normal) = (q - s.position).try_normalize() else {
            continue;
        };
        let rho = (radii[joint] - s.depth).max(0.0);
        out.push(Target {
            normal,
            ..Target::at(at, s.position + normal * rho, weight)
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn disc(w: usize, h: usize, c: DVec2, r: f64) -> Vec<f32> {
        // The exact distance to the background of a disc (brute force).
        let inside = |x: usize, y: usize| (DVec2::new(x as f64, y as f64) - c).length() <= r;
        let mut out = vec![0f32; w * h];
        for y in 0..h {
            for x in 0..w {
                if !inside(x, y) {
                    continue;
                }
                let mut best = f64::INFINITY;
                for yy in 0..h {
                    for xx in 0..w {
                        if !inside(xx, yy) {
                            let d = ((x as f64 - xx as f64).powi(2)
                                + (y as f64 - yy as f64).powi(2))
                            .sqrt();
                            best = best.min(d);
                        }
                    }
                }
                out[y * w + x] = best as f32;
            }
        }
        out
    }

    #[test]
    fn the_outline_is_the_ring_of_pixels_next_to_the_background() {
        let (w, h, c, r) = (40, 40, DVec2::new(20.0, 20.0), 10.0);
        let d = disc(w, h, c, r);
        let map = Map::new(&d, w, h).unwrap();
        let mut all = Outline::new(10_000);
        all.extract(&map, (0, 0), (w, h));
        // Every sample within a pixel of the circle, and every pixel of
        // the ring found.
        let ring = (0..w * h).filter(|&i| d[i] > 0.0 && d[i] < 1.5).count();
        assert_eq!(all.samples.len(), ring);
        for s in &all.samples {
            let off = (s.position - c).length() - r;
            assert!((-1.5..=0.0).contains(&off), "{s:?}: {off}");
        }
        // At most the capacity, spread round the whole circle.
        let mut few = Outline::new(12);
        few.extract(&map, (0, 0), (w, h));
        assert!(
            few.samples.len() <= 12 && few.samples.len() >= 6,
            "{}",
            few.samples.len()
        );
        let above = few.samples.iter().filter(|s| s.position.y < c.y).count();
        assert!(
            above >= 2 && few.samples.len() - above >= 2,
            "{:?}",
            few.samples
        );
        // A box clips the samples.
        let mut left = Outline::new(10_000);
        left.extract(&map, (0, 0), (20, h));
        assert!(left.samples.iter().all(|s| s.position.x < 20.0));
        assert!(!left.samples.is_empty());
    }

    /// A radius follows the depths read along its bone, and ignores one
    /// deeper than 1.3× (a limb in contact) or shallower than 1/1.3 (a
    /// bone half off the silhouette, a limb leaving the frame).
    #[test]
    fn a_radius_follows_its_limb_and_not_a_contact() {
        let model = Model::preset("arm2").unwrap();
        let mut frames = vec![Frame::default(); model.dof()];
        skelstream_model::kinematics::forward(&model, &model.initial(), &mut frames);
        let (w, h) = (640, 480);
        let mut widths = Widths::new(&model);
        let read = |widths: &mut Widths, depth: f32| {
            let flat = vec![depth; w * h];
            widths.update(&model, &frames, &Map::new(&flat, w, h).unwrap());
            widths.radii.clone()
        };
        assert_eq!(read(&mut widths, 8.0), vec![8.0, 8.0], "the first reading");
        let near = read(&mut widths, 9.0);
        assert!(near.iter().all(|r| (r - 8.3).abs() < 1e-9), "{near:?}");
        for depth in [12.0, 5.0, 0.0] {
            assert_eq!(read(&mut widths, depth), near, "a depth of {depth}");
        }
        widths.reset();
        assert_eq!(read(&mut widths, 5.0), vec![5.0, 5.0], "after a reset");
        // Clean readings outside the band five times in a row: the radius
        // was taken wrong (from a wrong pose) and starts again from them.
        for k in 1..5 {
            assert_eq!(read(&mut widths, 8.0), vec![5.0, 5.0], "reading {k}");
        }
        assert_eq!(read(&mut widths, 8.0), vec![8.0, 8.0]);
    }

    /// A bone with another capsule within reach of its discs (two legs
    /// closed together) is not read: the map is deeper there than either
    /// limb is wide.
    #[test]
    fn a_limb_against_another_is_not_read() {
        let model = Model::preset("stick-figure").unwrap();
        let name = |j: usize| model.joints[j].name.as_str();
        let legs = ["left_hip", "left_knee", "right_hip", "right_knee"];
        let mut frames = vec![Frame::default(); model.dof()];
        let (w, h) = (640, 480);
        let map = |d: f32| vec![d; w * h];
        let mut widths = Widths::new(&model);
        let mut pose = model.initial();
        skelstream_model::kinematics::forward(&model, &pose, &mut frames);
        let first = map(8.0);
        widths.update(&model, &frames, &Map::new(&first, w, h).unwrap());
        for j in 0..model.dof() {
            if legs.contains(&name(j)) {
                assert_eq!(widths.radii[j], 8.0, "{}", name(j));
            }
        }
        // The legs straight down, one over the other.
        for (j, p) in pose.iter_mut().enumerate() {
            if legs.contains(&name(j)) {
                *p = 0.0;
            }
        }
        skelstream_model::kinematics::forward(&model, &pose, &mut frames);
        let deep = map(9.0);
        widths.update(&model, &frames, &Map::new(&deep, w, h).unwrap());
        let mut read = 0;
        for j in 0..model.dof() {
            if legs.contains(&name(j)) {
                assert_eq!(widths.radii[j], 8.0, "{}", name(j));
            } else if (widths.radii[j] - 8.3).abs() < 1e-9 {
                read += 1;
            }
        }
        assert!(read >= 1, "a limb apart is read: {:?}", widths.radii);
    }

    #[test]
    fn the_map_is_read_between_its_pixels() {
        let d = [0.0, 1.0, 2.0, 3.0];
        let m = Map::new(&d, 2, 2).unwrap();
        assert_eq!(m.at(DVec2::new(0.5, 0.5)), 1.5);
        assert_eq!(m.at(DVec2::new(0.0, 0.5)), 1.0);
        assert_eq!(m.at(DVec2::new(-1.0, 0.0)), 0.0);
        assert!(Map::new(&d, 3, 2).is_none());
    }
}
