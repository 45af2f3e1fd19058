//! The synthetic source: an articulated model drawn as capsules along a
//! smooth trajectory, with its ground truth.

use glam::DVec2;
use tracker::Model;
use tracker::kinematics::{Frame, Point, forward, point};
use tracker::model::JointKind;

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
}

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
        }
    }

    /// The parameters at frame `t` (frame 0 is the initial pose).
    pub fn params(&self, t: usize, out: &mut [f64]) {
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
        let start = f.origin - tracker::kinematics::rotate(model.joints[i].link, f.angle);
        capsule(mask, width, height, start, f.origin, radii[i]);
    }
    for e in 0..model.effectors.len() {
        let (p, _) = point(model, frames, Point::Effector(e));
        let j = model.effectors[e].joint;
        let base = frames[j].origin;
        capsule(mask, width, height, base, p, radii[j]);
    }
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
