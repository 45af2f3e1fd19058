//! The synthetic source: an articulated model drawn as capsules along a
//! smooth trajectory, with its ground truth.

use glam::DVec2;
use skelstream_model::JointKind;
use skelstream_model::Model;
use skelstream_model::kinematics::{Frame, Point, forward, point};

/// How the figure looks and moves.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Style {
    /// Limb radius in pixels at rest.
    pub radius: f64,
    /// Relative amplitude of the limb-width breathing (0: rigid).
    pub width_variation: f64,
    /// Probability of flipping a pixel on the outline (0: clean).
    pub boundary_noise: f64,
    /// Fraction of each joint's range (around its initial value) swept.
    pub amplitude: f64,
    /// Frames per trajectory period, roughly.
    pub period: f64,
}

impl Default for Style {
    fn default() -> Self {
        Style {
            radius: 8.0,
            width_variation: 0.15,
            boundary_noise: 0.0,
            amplitude: 0.35,
            period: 240.0,
        }
    }
}

/// A deterministic, smooth trajectory: each joint a sum of two sines with
/// frequencies and phases drawn from the seed, inside its limits, starting
/// at the initial pose (every sine starts at 0).
pub struct Trajectory {
    terms: Vec<[(f64, f64); 2]>,
    centre: Vec<f64>,
    range: Vec<f64>,
    /// A choreography instead of the sines, if any ([`Trajectory::crossing`]).
    keys: Vec<(f64, Vec<f64>)>,
}

/// A key of a choreography: its frame, what it shows, and the joints
/// (by name) away from the initial pose.
type Key = (f64, &'static str, &'static [(&'static str, f64)]);

/// The stick figure's choreography of limbs crossing on purpose
/// ([`Trajectory::crossing`]): (frame, what it is, joints away from the
/// initial pose), each key reached from the last by a cosine ease.
const CROSSING: &[Key] = &[
    (0.0, "rest", &[]),
    // Crossed arms: each upper arm down its side, its forearm folded back
    // across the torso and over the other forearm.
    (
        60.0,
        "arms crossed",
        &[
            ("left_shoulder", -60.0),
            ("left_elbow", -140.0),
            ("right_shoulder", 60.0),
            ("right_elbow", 140.0),
            ("root_x", 12.0),
        ],
    ),
    (
        95.0,
        "arms crossed",
        &[
            ("left_shoulder", -55.0),
            ("left_elbow", -145.0),
            ("right_shoulder", 55.0),
            ("right_elbow", 145.0),
            ("root_x", 12.0),
        ],
    ),
    (150.0, "rest", &[]),
    // A clap above the head: the hands meet, part a little, meet again.
    (
        200.0,
        "clap",
        &[
            ("left_shoulder", 70.0),
            ("left_elbow", 55.0),
            ("right_shoulder", -70.0),
            ("right_elbow", -55.0),
        ],
    ),
    (
        222.0,
        "clap apart",
        &[
            ("left_shoulder", 60.0),
            ("left_elbow", 25.0),
            ("right_shoulder", -60.0),
            ("right_elbow", -25.0),
        ],
    ),
    (
        244.0,
        "clap",
        &[
            ("left_shoulder", 70.0),
            ("left_elbow", 55.0),
            ("right_shoulder", -70.0),
            ("right_elbow", -55.0),
        ],
    ),
    (300.0, "rest", &[("root_x", -10.0)]),
    // A step across: the thighs together, the shins crossed below the
    // knees.
    (
        360.0,
        "step across",
        &[
            ("left_hip", 5.0),
            ("left_knee", -35.0),
            ("right_hip", -5.0),
            ("right_knee", 35.0),
            ("root_x", -10.0),
        ],
    ),
    (
        400.0,
        "step across",
        &[
            ("left_hip", 3.0),
            ("left_knee", -40.0),
            ("right_hip", -3.0),
            ("right_knee", 40.0),
            ("root_x", 5.0),
        ],
    ),
    (460.0, "rest", &[]),
    // Arms crossed and legs together at once, the body leaning.
    (
        520.0,
        "arms crossed, legs together",
        &[
            ("left_shoulder", -60.0),
            ("left_elbow", -140.0),
            ("right_shoulder", 60.0),
            ("right_elbow", 140.0),
            ("left_hip", 2.0),
            ("left_knee", 0.0),
            ("right_hip", -2.0),
            ("right_knee", 0.0),
            ("hip", 12.0),
        ],
    ),
    (600.0, "rest", &[]),
];

fn mix(seed: u64, i: u64) -> f64 {
    let mut x = seed ^ i.wrapping_mul(0x9e3779b97f4a7c15);
    x ^= x >> 33;
    x = x.wrapping_mul(0xff51afd7ed558ccd);
    x ^= x >> 33;
    x = x.wrapping_mul(0xc4ceb9fe1a85ec53);
    x ^= x >> 33;
    (x >> 11) as f64 / (1u64 << 53) as f64
}

impl Trajectory {
    pub fn new(model: &Model, style: &Style, seed: u64) -> Self {
        let (mut terms, mut centre, mut range) = (Vec::new(), Vec::new(), Vec::new());
        for (i, j) in model.joints.iter().enumerate() {
            let i = i as u64 * 8;
            let w = 2.0 * std::f64::consts::PI / style.period;
            terms.push([
                (w * (0.6 + 0.8 * mix(seed, i)), mix(seed, i + 1) * 0.5 + 0.5),
                (w * (1.3 + 1.2 * mix(seed, i + 2)), mix(seed, i + 3) * 0.5),
            ]);
            let (lo, hi) = j.limits;
            // Swing around the initial value, never past a limit.
            let span = match j.kind {
                JointKind::Revolute => {
                    (hi.min(j.initial + 180.0) - lo.max(j.initial - 180.0)).min(360.0)
                }
                JointKind::Prismatic => {
                    (hi.min(j.initial + 100.0) - lo.max(j.initial - 100.0)).min(200.0)
                }
            };
            let room = (j.initial - lo).min(hi - j.initial).max(0.0);
            centre.push(j.initial);
            range.push((style.amplitude * span * 0.5).min(room));
        }
        Trajectory {
            terms,
            centre,
            range,
            keys: Vec::new(),
        }
    }

    /// The stick figure's limbs crossing on purpose, repeated every 600
    /// frames: arms crossed over the torso, a clap above the head (the
    /// hands meet twice), a step across (the thighs together, the shins
    /// crossed), then arms crossed and legs together at once, each pose
    /// reached from the last by a cosine ease and held a little
    /// (`CROSSING`). An error naming the joint for a model without the
    /// stick figure's joints.
    pub fn crossing(model: &Model) -> Result<Trajectory, String> {
        let mut keys = Vec::with_capacity(CROSSING.len());
        for &(t, _, moved) in CROSSING {
            let mut pose = model.initial();
            for &(name, v) in moved {
                let i = model
                    .joints
                    .iter()
                    .position(|j| j.name == name)
                    .ok_or_else(|| {
                        format!(
                            "motion \"crossing\" is the stick figure's: model {} has no joint {name}",
                            model.name
                        )
                    })?;
                pose[i] = v;
            }
            model.clamp(&mut pose);
            keys.push((t, pose));
        }
        Ok(Trajectory {
            terms: Vec::new(),
            centre: Vec::new(),
            range: Vec::new(),
            keys,
        })
    }

    /// The trajectory `motion` names, for `model` (the sines drawn from
    /// `seed` in `style`'s amplitude and period).
    pub fn of(
        motion: crate::params::Motion,
        model: &Model,
        style: &Style,
        seed: u64,
    ) -> Result<Trajectory, String> {
        match motion {
            crate::params::Motion::Sines => Ok(Trajectory::new(model, style, seed)),
            crate::params::Motion::Crossing => Trajectory::crossing(model),
        }
    }

    /// What the choreography shows at frame `t` (the key nearest in
    /// time); `None` for the sines.
    pub fn phase(&self, t: usize) -> Option<&'static str> {
        if self.keys.is_empty() {
            return None;
        }
        let period = self.keys.last().expect("keys").0;
        let t = t as f64 % period;
        CROSSING
            .iter()
            .min_by(|a, b| (a.0 - t).abs().total_cmp(&(b.0 - t).abs()))
            .map(|k| k.1)
    }

    /// The parameters at frame `t` (frame 0 is the initial pose).
    pub fn params(&self, t: usize, out: &mut [f64]) {
        if !self.keys.is_empty() {
            // Between two keys, a cosine ease (still at each key).
            let period = self.keys.last().expect("keys").0;
            let t = t as f64 % period;
            let k = self.keys.iter().rposition(|k| k.0 <= t).unwrap_or(0);
            let (t0, a) = (&self.keys[k].0, &self.keys[k].1);
            let (t1, b) = (&self.keys[k + 1].0, &self.keys[k + 1].1);
            let u = 0.5 - 0.5 * (std::f64::consts::PI * (t - t0) / (t1 - t0)).cos();
            for ((o, a), b) in out.iter_mut().zip(a).zip(b) {
                *o = a + u * (b - a);
            }
            return;
        }
        let t = t as f64;
        for (i, o) in out.iter_mut().enumerate() {
            let [(w1, a1), (w2, a2)] = self.terms[i];
            let s = (a1 * (w1 * t).sin() + a2 * (w2 * t).sin()) / (a1 + a2);
            *o = self.centre[i] + self.range[i] * s;
        }
    }
}

/// Draws the model at `params` into `mask` (`width × height`, 1 on the
/// figure): a capsule along every link of non-zero length, and a disc at
/// each effector, of radius `radius(link)`.
pub fn render(
    model: &Model,
    params: &[f64],
    radii: &[f64],
    frames: &mut [Frame],
    mask: &mut [u8],
    width: usize,
    height: usize,
) {
    forward(model, params, frames);
    mask.fill(0);
    for (i, f) in frames.iter().enumerate() {
        // The link runs from the joint's moved origin (the pivot, or the
        // slide's end) to the frame's origin.
        let start = f.origin - skelstream_model::kinematics::rotate(model.joints[i].link, f.angle);
        capsule(mask, width, height, start, f.origin, radii[i]);
    }
    for e in 0..model.effectors.len() {
        let (p, _) = point(model, frames, Point::Effector(e));
        let j = model.effectors[e].joint;
        let base = frames[j].origin;
        capsule(mask, width, height, base, p, radii[j]);
    }
}

/// How far apart the drawn limbs are, in pixels: the smallest gap between
/// two capsules of the drawing (as [`render`] draws them at `params`) that
/// do not meet at a joint, and between the outer halves of two that do.
/// Below 0, limbs touch or overlap: a forearm across the torso, legs
/// crossing, two thighs closed together. The silhouette then no longer
/// shows them apart, which leg is which or where a hidden elbow is, and the
/// pose cannot be read from it whatever the tracker (a self-occlusion).
/// `frames` is scratch of the model's dof. +inf for a single limb.
pub fn clearance(model: &Model, params: &[f64], radii: &[f64], frames: &mut [Frame]) -> f64 {
    closest_limbs(model, params, radii, frames).0
}

/// [`clearance`], and the two limbs that are closest: each the index of a
/// joint (its link's capsule), or the model's dof plus an effector's index
/// (the capsule from its joint's frame to it). `None` for a single limb.
pub fn closest_limbs(
    model: &Model,
    params: &[f64],
    radii: &[f64],
    frames: &mut [Frame],
) -> (f64, Option<(usize, usize)>) {
    forward(model, params, frames);
    // The capsules: (start, end, radius), as `render` draws them.
    let link = |i: usize| {
        let f = &frames[i];
        let start = f.origin - skelstream_model::kinematics::rotate(model.joints[i].link, f.angle);
        (start, f.origin, radii[i])
    };
    let effector = |e: usize| {
        let j = model.effectors[e].joint;
        (
            frames[j].origin,
            point(model, frames, Point::Effector(e)).0,
            radii[j],
        )
    };
    let capsules = (0..model.dof())
        .map(link)
        .chain((0..model.effectors.len()).map(effector))
        .enumerate()
        .filter(|(_, (a, b, _))| (*b - *a).length() > 1e-9);
    let (mut gap, mut pair) = (f64::INFINITY, None);
    for (k, (ka, (a0, a1, ra))) in capsules.clone().enumerate() {
        for (kb, (b0, b1, rb)) in capsules.clone().skip(k + 1) {
            let close = |p: DVec2, q: DVec2| (p - q).length() < 1e-6;
            // Two limbs meeting at a joint always touch there: what counts
            // is whether their outer halves do (they do when the angle
            // between them closes).
            let shared = [(a0, b0), (a0, b1), (a1, b0), (a1, b1)]
                .into_iter()
                .position(|(p, q)| close(p, q));
            let d = match shared {
                None => segment_distance(a0, a1, b0, b1),
                Some(s) => {
                    let (pa, fa) = if s < 2 { (a0, a1) } else { (a1, a0) };
                    let (pb, fb) = if s % 2 == 0 { (b0, b1) } else { (b1, b0) };
                    segment_distance((pa + fa) * 0.5, fa, (pb + fb) * 0.5, fb)
                }
            };
            if d - ra - rb < gap {
                (gap, pair) = (d - ra - rb, Some((ka, kb)));
            }
        }
    }
    (gap, pair)
}

/// The distance between segments ab and cd (0 when they cross).
fn segment_distance(a: DVec2, b: DVec2, c: DVec2, d: DVec2) -> f64 {
    let to_segment = |p: DVec2, a: DVec2, b: DVec2| {
        let ab = b - a;
        let t = if ab.length_squared() > 0.0 {
            ((p - a).dot(ab) / ab.length_squared()).clamp(0.0, 1.0)
        } else {
            0.0
        };
        (p - (a + ab * t)).length()
    };
    let side = |p: DVec2, a: DVec2, b: DVec2| (b - a).perp_dot(p - a);
    let crosses = side(c, a, b) * side(d, a, b) < 0.0 && side(a, c, d) * side(b, c, d) < 0.0;
    if crosses {
        return 0.0;
    }
    to_segment(a, c, d)
        .min(to_segment(b, c, d))
        .min(to_segment(c, a, b))
        .min(to_segment(d, a, b))
}

/// The radius of every link at frame `t`: the style's radius, breathing by
/// `width_variation` with a phase per link.
pub fn radii(model: &Model, style: &Style, seed: u64, t: usize, out: &mut [f64]) {
    for (i, o) in out.iter_mut().enumerate().take(model.dof()) {
        let phase = 2.0 * std::f64::consts::PI * mix(seed, 1000 + i as u64);
        *o = style.radius
            * (1.0
                + style.width_variation
                    * (2.0 * std::f64::consts::PI * t as f64 / (0.7 * style.period) + phase).sin());
    }
}

/// Flips outline pixels with probability `p` (deterministic for `seed`, `t`).
pub fn boundary_noise(
    mask: &mut [u8],
    width: usize,
    height: usize,
    p: f64,
    seed: u64,
    t: usize,
    scratch: &mut Vec<u8>,
) {
    if p <= 0.0 || width < 3 || height < 3 {
        return;
    }
    scratch.clear();
    scratch.extend_from_slice(mask);
    for y in 1..height - 1 {
        for x in 1..width - 1 {
            let i = y * width + x;
            let v = scratch[i];
            if (scratch[i - 1] != v
                || scratch[i + 1] != v
                || scratch[i - width] != v
                || scratch[i + width] != v)
                && mix(seed ^ (t as u64) << 20, i as u64) < p
            {
                mask[i] ^= 1;
            }
        }
    }
}

fn capsule(mask: &mut [u8], w: usize, h: usize, a: DVec2, b: DVec2, r: f64) {
    if r <= 0.0 {
        return;
    }
    let (lo, hi) = (a.min(b) - DVec2::splat(r), a.max(b) + DVec2::splat(r));
    let clampi = |v: f64, n: usize| (v.max(0.0) as usize).min(n);
    let d = b - a;
    let len2 = d.length_squared();
    for y in clampi(lo.y.floor(), h)..clampi(hi.y.ceil() + 1.0, h) {
        for x in clampi(lo.x.floor(), w)..clampi(hi.x.ceil() + 1.0, w) {
            let p = DVec2::new(x as f64, y as f64) - a;
            let t = if len2 > 0.0 {
                (p.dot(d) / len2).clamp(0.0, 1.0)
            } else {
                0.0
            };
            if (p - d * t).length_squared() <= r * r {
                mask[y * w + x] = 1;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The choreography is at each key's pose on its frame, moves
    /// smoothly between keys (no step over 4° a frame), and its poses
    /// cross the limbs they say: the two forearms over each other with
    /// the arms crossed, the hands at the clap, the shins at the step
    /// across (each pair's capsules overlapping). Another model is refused
    /// with the joint it lacks. Seen failing with the ease's phase
    /// reversed (not at the key's pose on its frame) and with the right
    /// forearm not folded back at the arms crossed (40° and 45° for 140°
    /// and 145°: the forearms 5.5 px apart).
    #[test]
    fn the_crossing_choreography_crosses_the_limbs_it_names() {
        let m = Model::preset("stick-figure").unwrap();
        let tr = Trajectory::crossing(&m).unwrap();
        let n = m.dof();
        let joint = |name: &str| m.joints.iter().position(|j| j.name == name).unwrap();
        let (mut q, mut prev) = (vec![0.0; n], vec![0.0; n]);
        tr.params(0, &mut prev);
        assert_eq!(prev, m.initial());
        for t in 1..1200 {
            tr.params(t, &mut q);
            let step = q
                .iter()
                .zip(&prev)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max);
            assert!(step <= 4.0, "frame {t}: a step of {step:.1}");
            prev.copy_from_slice(&q);
        }
        // The gap between joints a's and b's capsules (radius 8).
        let mut frames = vec![Frame::default(); n];
        let mut gap = |q: &[f64], a: usize, b: usize| {
            forward(&m, q, &mut frames);
            let ends = |i: usize| {
                let f = &frames[i];
                let start =
                    f.origin - skelstream_model::kinematics::rotate(m.joints[i].link, f.angle);
                (start, f.origin)
            };
            let ((a0, a1), (b0, b1)) = (ends(a), ends(b));
            segment_distance(a0, a1, b0, b1) - 16.0
        };
        for (t, a, b) in [
            (60, "left_elbow", "right_elbow"),
            (200, "left_elbow", "right_elbow"),
            (360, "left_knee", "right_knee"),
        ] {
            tr.params(t, &mut q);
            let g = gap(&q, joint(a), joint(b));
            assert!(g < 0.0, "frame {t}: {a} and {b} {g:.1} px apart");
        }
        // At rest the forearms are apart.
        tr.params(0, &mut q);
        assert!(gap(&q, joint("left_elbow"), joint("right_elbow")) > 0.0);
        let err = Trajectory::crossing(&Model::preset("arm3").unwrap())
            .err()
            .unwrap();
        assert!(err.contains("left_shoulder"), "{err}");
    }

    #[test]
    fn trajectory_starts_at_the_initial_pose_and_stays_in_the_limits() {
        for name in Model::PRESET_NAMES {
            let m = Model::preset(name).unwrap();
            let tr = Trajectory::new(&m, &Style::default(), 7);
            let mut q = vec![0.0; m.dof()];
            tr.params(0, &mut q);
            assert_eq!(q, m.initial());
            for t in 0..2000 {
                tr.params(t, &mut q);
                for (v, j) in q.iter().zip(&m.joints) {
                    assert!(*v >= j.limits.0 && *v <= j.limits.1, "{name} t={t}");
                }
            }
        }
    }

    #[test]
    fn clearance_measures_how_far_apart_the_limbs_are() {
        let m = Model::preset("stick-figure").unwrap();
        let mut frames = vec![Frame::default(); m.dof()];
        let radii = vec![8.0; m.dof()];
        let hip = |q: &mut Vec<f64>, left: f64, right: f64| {
            q[8] = left;
            q[10] = right;
        };
        // At rest the thighs, 30° apart, are the closest pair: their outer
        // halves start 37.5 px from the hip, 2·37.5·sin 15° apart, less
        // two radii of 8.
        let mut q = m.initial();
        let rest = clearance(&m, &q, &radii, &mut frames);
        let expected = 75.0 * 15f64.to_radians().sin() - 16.0;
        assert!((rest - expected).abs() < 1e-9, "{rest} vs {expected}");
        assert_eq!(closest_limbs(&m, &q, &radii, &mut frames).1, Some((8, 10)));
        // Legs closed: the thighs lie on each other.
        hip(&mut q, 0.0, 0.0);
        let closed = clearance(&m, &q, &radii, &mut frames);
        assert!((closed + 16.0).abs() < 1e-9, "{closed}");
        // Wider apart, further apart; thinner limbs, further apart.
        hip(&mut q, 30.0, -30.0);
        let wide = clearance(&m, &q, &radii, &mut frames);
        assert!(wide > rest, "{wide} vs {rest}");
        assert!(clearance(&m, &q, &vec![4.0; m.dof()], &mut frames) > wide);
        // A forearm folded back across the torso touches it.
        let mut q = m.initial();
        q[4] = -80.0; // left upper arm down along the side
        q[5] = -150.0; // forearm folded back, towards the body
        assert!(clearance(&m, &q, &radii, &mut frames) < 0.0);
        let (_, pair) = closest_limbs(&m, &q, &radii, &mut frames);
        assert!(pair.is_some_and(|(a, b)| a == 5 || b == 5), "{pair:?}");
        // A chain alone: its straight links meet only at their joints.
        let arm = Model::preset("arm2").unwrap();
        let mut f2 = vec![Frame::default(); arm.dof()];
        assert!(clearance(&arm, &arm.initial(), &[8.0, 8.0], &mut f2) > 0.0);
    }

    #[test]
    fn render_covers_the_effectors() {
        let m = Model::preset("arm2").unwrap();
        let (w, h) = (640, 480);
        let mut mask = vec![0u8; w * h];
        let mut frames = vec![Frame::default(); m.dof()];
        render(&m, &m.initial(), &[8.0, 8.0], &mut frames, &mut mask, w, h);
        let (p, _) = point(&m, &frames, Point::Effector(0));
        assert_eq!(mask[p.y.round() as usize * w + p.x.round() as usize], 1);
        assert_eq!(mask[240 * w + 320], 1, "the base");
        assert_eq!(mask[0], 0);
    }
}
