//! Forward kinematics and the analytic Jacobian.

use glam::DVec2;

use crate::{JointKind, Model};

/// One joint's frames for a given parameter vector.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Frame {
    /// The point the joint turns about or slides from (its parent frame's
    /// origin), in the image.
    pub pivot: DVec2,
    /// The parent frame's angle, radians (a prismatic axis turns with it).
    pub parent_angle: f64,
    /// This joint's frame after its motion and its link: origin and angle.
    pub origin: DVec2,
    pub angle: f64,
    /// `(cos, sin)` of `angle` and of `parent_angle`, computed once by
    /// [`forward`] (every point and Jacobian column of the frame turns by
    /// them: the solver's evaluations would compute them per target).
    pub turn: DVec2,
    pub parent_turn: DVec2,
}

#[inline]
pub fn rotate(v: DVec2, angle: f64) -> DVec2 {
    let (s, c) = angle.sin_cos();
    turn(v, DVec2::new(c, s))
}

/// `v` turned by the rotation `(cos, sin)`.
#[inline]
pub fn turn(v: DVec2, cs: DVec2) -> DVec2 {
    DVec2::new(cs.x * v.x - cs.y * v.y, cs.y * v.x + cs.x * v.y)
}

/// A point of the model that a target can name.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Point {
    Effector(usize),
    /// A joint's pivot.
    Joint(usize),
    /// A point of joint `joint`'s link, `permille` thousandths of the way
    /// from the joint (after its motion) to the link's end.
    Along {
        joint: usize,
        permille: u16,
    },
}

/// The frames of every joint for `params` (joints come after their
/// parents, so one pass suffices).
pub fn forward(model: &Model, params: &[f64], frames: &mut [Frame]) {
    for (i, j) in model.joints.iter().enumerate() {
        let (pivot, parent_angle, parent_turn) = match j.parent {
            None => {
                let (s, c) = model.base_angle.sin_cos();
                (model.base_position, model.base_angle, DVec2::new(c, s))
            }
            Some(p) => (frames[p].origin, frames[p].angle, frames[p].turn),
        };
        let (moved, angle, cs) = match j.kind {
            JointKind::Revolute => {
                let angle = parent_angle + params[i].to_radians();
                let (s, c) = angle.sin_cos();
                (pivot, angle, DVec2::new(c, s))
            }
            JointKind::Prismatic => (
                pivot + turn(j.axis * params[i], parent_turn),
                parent_angle,
                parent_turn,
            ),
        };
        frames[i] = Frame {
            pivot,
            parent_angle,
            origin: moved + turn(j.link, cs),
            angle,
            turn: cs,
            parent_turn,
        };
    }
}

/// The position of a point, and the joint whose frame carries it (`None`
/// for a fixed point: the pivot of a joint on the base).
pub fn point(model: &Model, frames: &[Frame], p: Point) -> (DVec2, Option<usize>) {
    match p {
        Point::Effector(e) => {
            let eff = &model.effectors[e];
            let f = &frames[eff.joint];
            (f.origin + turn(eff.offset, f.turn), Some(eff.joint))
        }
        Point::Joint(j) => (frames[j].pivot, model.joints[j].parent),
        Point::Along { joint, permille } => {
            let f = &frames[joint];
            let link = turn(model.joints[joint].link, f.turn);
            (
                f.origin - link * (1.0 - permille as f64 / 1000.0),
                Some(joint),
            )
        }
    }
}

/// Per joint, the set of its ancestors and itself (bit i = joint i), for
/// models of up to 64 joints.
pub fn ancestry(model: &Model) -> Vec<u64> {
    let mut a = vec![0u64; model.joints.len()];
    for (i, j) in model.joints.iter().enumerate() {
        a[i] = (1u64 << i) | j.parent.map_or(0, |p| a[p]);
    }
    a
}

/// The Jacobian column of joint `i` for a point at `p`: d p / d q_i, in
/// pixels per degree (revolute) or per pixel (prismatic).
#[inline]
pub fn column(model: &Model, frames: &[Frame], i: usize, p: DVec2) -> DVec2 {
    let f = &frames[i];
    match model.joints[i].kind {
        JointKind::Revolute => {
            let r = p - f.pivot;
            DVec2::new(-r.y, r.x) * std::f64::consts::PI / 180.0
        }
        JointKind::Prismatic => turn(model.joints[i].axis, f.parent_turn),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn forward_kinematics_by_hand() {
        let m = Model::preset("arm2").unwrap();
        let mut f = vec![Frame::default(); 2];
        forward(&m, &[90.0, -90.0], &mut f);
        // Shoulder at (320, 240), upper arm 100 along +y (90°), forearm 80
        // back along +x.
        let (hand, _) = point(&m, &f, Point::Effector(0));
        assert!((hand - DVec2::new(400.0, 340.0)).length() < 1e-9, "{hand}");
        assert!((f[1].pivot - DVec2::new(320.0, 340.0)).length() < 1e-9);
        let m6 = Model::preset("arm6").unwrap();
        let mut f6 = vec![Frame::default(); 6];
        forward(&m6, &[0.0, 0.0, 30.0, 0.0, 0.0, 0.0], &mut f6);
        let (tip, _) = point(&m6, &f6, Point::Effector(0));
        // Straight: 50 + 45 + 30 (the slide) + 0 + 40 + 35 + 25.
        assert!(
            (tip - DVec2::new(320.0 + 225.0, 240.0)).length() < 1e-9,
            "{tip}"
        );
    }

    #[test]
    fn jacobian_matches_finite_differences() {
        for name in Model::PRESET_NAMES {
            let m = Model::preset(name).unwrap();
            let n = m.dof();
            let anc = ancestry(&m);
            let q: Vec<f64> = m
                .initial()
                .iter()
                .enumerate()
                .map(|(i, v)| v + 3.0 * (i as f64).sin())
                .collect();
            let mut f = vec![Frame::default(); n];
            forward(&m, &q, &mut f);
            let points: Vec<Point> = (0..m.effectors.len())
                .map(Point::Effector)
                .chain((0..n).map(Point::Joint))
                .collect();
            for p in points {
                let (pos, attached) = point(&m, &f, p);
                for i in 0..n {
                    let analytic = match attached {
                        Some(a) if anc[a] & (1 << i) != 0 => column(&m, &f, i, pos),
                        _ => DVec2::ZERO,
                    };
                    let h = 1e-6;
                    let (mut qp, mut qm) = (q.clone(), q.clone());
                    qp[i] += h;
                    qm[i] -= h;
                    let mut fp = f.clone();
                    let mut fm = f.clone();
                    forward(&m, &qp, &mut fp);
                    forward(&m, &qm, &mut fm);
                    let numeric = (point(&m, &fp, p).0 - point(&m, &fm, p).0) / (2.0 * h);
                    assert!(
                        (numeric - analytic).length() < 1e-5,
                        "{name} {p:?} joint {i}: {numeric} vs {analytic}"
                    );
                }
            }
        }
    }
}
