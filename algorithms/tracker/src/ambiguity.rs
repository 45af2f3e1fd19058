//! The discrete ambiguities of an articulated figure in a silhouette: the
//! other poses that end its limbs where they end, which a fit from a wrong
//! start settles into and which its ends and bends cannot tell apart.
//!
//! - A **flip** of a two-link limb (an elbow, a knee): the middle joint
//!   mirrored across the line from the limb's base to its end, the end
//!   kept where it is. A fit from before a gap can bend an arm the wrong
//!   way and still put its hand on the skeleton's end point.
//! - A **swap** of two sibling limbs of the same shape (two legs, two
//!   arms), from some depth on: each takes the other's directions there,
//!   or, for their last links alone, each is aimed at the other's end.
//!   Over shins crossed, the skeleton shows the X and a fit can send each
//!   shin to the wrong foot; a swap from the knees exchanges the feet.
//!
//! The tracker tries them from a fitted pose that its silhouette does not
//! cover ([`crate::track`]), and keeps the one the silhouette explains
//! best. The moves are found once per model; applying one allocates
//! nothing.

use skelstream_model::kinematics::{Frame, forward};
use skelstream_model::{JointKind, Model};

/// One ambiguity of the model, as the joints it moves.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Move {
    /// `upper`'s elbow mirrored across the line from `upper`'s pivot to
    /// the end of `lower`'s link (`lower` is `upper`'s only child).
    Flip { upper: usize, lower: usize },
    /// Chains `a` and `b` (siblings at their first joint, one joint per
    /// depth) exchange their links' directions from `a[0]`, `b[0]` on;
    /// a single link each (the last links, from different pivots) is
    /// aimed at the other's end instead.
    Swap { a: Vec<usize>, b: Vec<usize> },
}

/// Links shorter than this (px) are not drawn: no limb to flip or swap.
const DRAWN_PX: f64 = 1.0;
/// Two chains are the same shape when each pair of their links differs
/// in length by at most this share.
const SAME_LENGTH: f64 = 0.25;

fn drawn(model: &Model, j: usize) -> bool {
    let joint = &model.joints[j];
    joint.kind == JointKind::Revolute && joint.link.length() >= DRAWN_PX
}

fn children(model: &Model, j: usize) -> impl Iterator<Item = usize> + '_ {
    (0..model.joints.len()).filter(move |&k| model.joints[k].parent == Some(j))
}

/// The only child of `j`, if `j` has exactly one and it is drawn.
fn only_drawn_child(model: &Model, j: usize) -> Option<usize> {
    let mut it = children(model, j);
    match (it.next(), it.next()) {
        (Some(c), None) if drawn(model, c) => Some(c),
        _ => None,
    }
}

/// The limb from `j` down: `j`, then each only drawn child.
fn chain(model: &Model, j: usize) -> Vec<usize> {
    let mut out = vec![j];
    while let Some(c) = only_drawn_child(model, *out.last().unwrap()) {
        out.push(c);
    }
    out
}

/// The model's ambiguities: a flip of every drawn joint whose only child
/// is drawn and carries only revolute joints (the subtree below is kept
/// in place by turning them back); a swap of every two sibling limbs of
/// the same shape that end, from each depth.
pub fn moves(model: &Model) -> Vec<Move> {
    let n = model.joints.len();
    let mut out = Vec::new();
    for upper in 0..n {
        if !drawn(model, upper) {
            continue;
        }
        let Some(lower) = only_drawn_child(model, upper) else {
            continue;
        };
        if children(model, lower).all(|g| model.joints[g].kind == JointKind::Revolute) {
            out.push(Move::Flip { upper, lower });
        }
    }
    for i in 0..n {
        for k in i + 1..n {
            let (ji, jk) = (&model.joints[i], &model.joints[k]);
            if ji.parent != jk.parent || !drawn(model, i) || !drawn(model, k) {
                continue;
            }
            let (a, b) = (chain(model, i), chain(model, k));
            // Limbs that end (nothing below their last joint), of the
            // same shape.
            let ends = |c: &[usize]| children(model, *c.last().unwrap()).next().is_none();
            let same = a.len() == b.len()
                && ends(&a)
                && ends(&b)
                && a.iter().zip(&b).all(|(&x, &y)| {
                    let (lx, ly) = (model.joints[x].link.length(), model.joints[y].link.length());
                    (lx - ly).abs() <= SAME_LENGTH * lx.max(ly)
                });
            if !same {
                continue;
            }
            for d in 0..a.len() {
                out.push(Move::Swap {
                    a: a[d..].to_vec(),
                    b: b[d..].to_vec(),
                });
            }
        }
    }
    out
}

/// The signed angle (radians) turning `u` onto `v`.
fn angle_between(u: glam::DVec2, v: glam::DVec2) -> f64 {
    u.perp_dot(v).atan2(u.dot(v))
}

/// The world direction (radians) of joint `j`'s link at `frames`.
fn direction(model: &Model, frames: &[Frame], j: usize) -> f64 {
    let l = model.joints[j].link;
    frames[j].angle + l.y.atan2(l.x)
}

/// `params` with `mv` applied, into `out`; `frames` is scratch. Returns
/// false, leaving `out` unspecified, when the moved pose is outside the
/// joint limits (by more than a degree: it is not the ambiguity).
pub fn apply(
    model: &Model,
    mv: &Move,
    params: &[f64],
    frames: &mut [Frame],
    out: &mut [f64],
) -> bool {
    out.copy_from_slice(params);
    forward(model, params, frames);
    match mv {
        &Move::Flip { upper, lower } => {
            let (a, b, c) = (
                frames[upper].pivot,
                frames[upper].origin,
                frames[lower].origin,
            );
            let axis = c - a;
            if axis.length_squared() < 1e-9 {
                return false;
            }
            // b mirrored across the line a c.
            let foot = a + axis * ((b - a).dot(axis) / axis.length_squared());
            let mirrored = 2.0 * foot - b;
            let d1 = angle_between(b - a, mirrored - a);
            let c1 = a + skelstream_model::kinematics::rotate(c - a, d1);
            let d2 = angle_between(c1 - mirrored, c - mirrored);
            out[upper] += d1.to_degrees();
            out[lower] += d2.to_degrees();
            // The joints below keep their directions in the image.
            for g in children(model, lower) {
                out[g] -= (d1 + d2).to_degrees();
            }
        }
        Move::Swap { a, b } if a.len() == 1 => {
            // One link each (two shins, two forearms, from different
            // pivots): each aimed at the other's end.
            let (x, y) = (a[0], b[0]);
            for (from, to) in [(x, y), (y, x)] {
                let aim = frames[to].origin - frames[from].pivot;
                if aim.length_squared() < 1e-9 {
                    return false;
                }
                let l = model.joints[from].link;
                let q = aim.y.atan2(aim.x) - frames[from].parent_angle - l.y.atan2(l.x);
                out[from] = wrap_deg(q.to_degrees(), params[from]);
            }
        }
        Move::Swap { a, b } => {
            // Each chain's parent frame angle, as it becomes level by
            // level (the first level's parent is not moved).
            let (mut pa, mut pb) = (frames[a[0]].parent_angle, frames[b[0]].parent_angle);
            for (&x, &y) in a.iter().zip(b) {
                let (dx, dy) = (direction(model, frames, x), direction(model, frames, y));
                let (lx, ly) = (model.joints[x].link, model.joints[y].link);
                let qx = dy - pa - lx.y.atan2(lx.x);
                let qy = dx - pb - ly.y.atan2(ly.x);
                out[x] = wrap_deg(qx.to_degrees(), params[x]);
                out[y] = wrap_deg(qy.to_degrees(), params[y]);
                pa += out[x].to_radians();
                pb += out[y].to_radians();
            }
        }
    }
    let mut clamped = true;
    for (p, j) in out.iter_mut().zip(&model.joints) {
        let c = p.clamp(j.limits.0, j.limits.1);
        clamped &= (c - *p).abs() <= 1.0;
        *p = c;
    }
    clamped
}

/// `deg` plus the multiple of 360° that brings it nearest `near`.
fn wrap_deg(deg: f64, near: f64) -> f64 {
    deg - 360.0 * ((deg - near) / 360.0).round()
}

#[cfg(test)]
mod tests {
    use super::*;
    use skelstream_model::kinematics::{Point, point};

    fn ends(model: &Model, params: &[f64]) -> Vec<glam::DVec2> {
        let mut frames = vec![Frame::default(); model.dof()];
        forward(model, params, &mut frames);
        (0..model.effectors.len())
            .map(|e| point(model, &frames, Point::Effector(e)).0)
            .collect()
    }

    #[test]
    fn the_stick_figures_ambiguities_are_its_four_limbs_flipped_and_its_pairs_swapped() {
        let m = Model::preset("stick-figure").unwrap();
        let name = |j: usize| m.joints[j].name.as_str();
        let found: Vec<String> = moves(&m)
            .iter()
            .map(|mv| match mv {
                Move::Flip { upper, lower } => format!("flip {} {}", name(*upper), name(*lower)),
                Move::Swap { a, b } => format!("swap {} {}", name(a[0]), name(b[0])),
            })
            .collect();
        assert_eq!(
            found,
            [
                "flip left_shoulder left_elbow",
                "flip right_shoulder right_elbow",
                "flip left_hip left_knee",
                "flip right_hip right_knee",
                "swap left_shoulder right_shoulder",
                "swap left_elbow right_elbow",
                "swap left_hip right_hip",
                "swap left_knee right_knee",
            ]
        );
    }

    #[test]
    fn a_flip_keeps_the_ends_and_mirrors_the_elbow() {
        let m = Model::preset("stick-figure").unwrap();
        let mut pose = m.initial();
        let (ls, le) = (4, 5);
        assert_eq!(
            (m.joints[ls].name.as_str(), m.joints[le].name.as_str()),
            ("left_shoulder", "left_elbow")
        );
        pose[ls] = 10.0;
        pose[le] = 40.0;
        let mut frames = vec![Frame::default(); m.dof()];
        let mut out = vec![0.0; m.dof()];
        let flip = Move::Flip {
            upper: ls,
            lower: le,
        };
        assert!(apply(&m, &flip, &pose, &mut frames, &mut out));
        // The elbow bends the other way by as much; every end stays.
        assert!((out[le] + 40.0).abs() < 1e-9, "{}", out[le]);
        for (a, b) in ends(&m, &pose).iter().zip(ends(&m, &out)) {
            assert!((*a - b).length() < 1e-9);
        }
        // The elbow's point is mirrored across the line shoulder to hand.
        forward(&m, &pose, &mut frames);
        let (s, e, h) = (frames[ls].pivot, frames[ls].origin, frames[le].origin);
        forward(&m, &out, &mut frames);
        let e2 = frames[ls].origin;
        let u = (h - s).normalize();
        assert!(((e - s).dot(u) - (e2 - s).dot(u)).abs() < 1e-9);
        assert!(((e - s).perp_dot(u) + (e2 - s).perp_dot(u)).abs() < 1e-9);
        assert!((e - s).perp_dot(u).abs() > 5.0, "a bent arm");
        // Twice is the pose again.
        let mut back = vec![0.0; m.dof()];
        assert!(apply(&m, &flip, &out, &mut frames, &mut back));
        for (a, b) in back.iter().zip(&pose) {
            assert!((a - b).abs() < 1e-9);
        }
    }

    #[test]
    fn a_swap_exchanges_the_limbs_directions() {
        let m = Model::preset("stick-figure").unwrap();
        let all = moves(&m);
        let knees = all
            .iter()
            .find(|mv| matches!(mv, Move::Swap { a, .. } if m.joints[a[0]].name == "left_knee"))
            .unwrap();
        let mut pose = m.initial();
        let (lh, lk, rh, rk) = (8, 9, 10, 11);
        pose[lh] = 20.0;
        pose[lk] = -30.0;
        pose[rh] = -10.0;
        pose[rk] = 25.0;
        let mut frames = vec![Frame::default(); m.dof()];
        let mut out = vec![0.0; m.dof()];
        assert!(apply(&m, knees, &pose, &mut frames, &mut out));
        // The thighs stay; each shin points at the other's foot.
        assert_eq!((out[lh], out[rh]), (20.0, -10.0));
        forward(&m, &pose, &mut frames);
        let feet = [frames[lk].origin, frames[rk].origin];
        forward(&m, &out, &mut frames);
        for (knee, foot) in [(lk, feet[1]), (rk, feet[0])] {
            let (from, to) = (frames[knee].pivot, frames[knee].origin);
            assert!((to - from).perp_dot(foot - from).abs() < 1e-6);
            assert!((to - from).dot(foot - from) > 0.0);
        }
        // Two arms from one pivot exchange their directions.
        let arms = all
            .iter()
            .find(|mv| matches!(mv, Move::Swap { a, .. } if m.joints[a[0]].name == "left_shoulder"))
            .unwrap();
        let (ls, le, rs, re) = (4, 5, 6, 7);
        // (Both raised: the limits keep each arm on its side below.)
        pose[ls] = 100.0;
        pose[le] = 30.0;
        pose[rs] = -70.0;
        pose[re] = 40.0;
        assert!(apply(&m, arms, &pose, &mut frames, &mut out));
        forward(&m, &pose, &mut frames);
        let hands = [frames[le].origin, frames[re].origin];
        forward(&m, &out, &mut frames);
        // (The forearms are 50 px both: the hands trade places exactly.)
        assert!((frames[le].origin - hands[1]).length() < 1e-9);
        assert!((frames[re].origin - hands[0]).length() < 1e-9);
        // A swap the limits forbid (the left hip cannot go right) is refused.
        let hips = all
            .iter()
            .find(|mv| matches!(mv, Move::Swap { a, .. } if m.joints[a[0]].name == "left_hip"))
            .unwrap();
        assert!(!apply(&m, hips, &pose, &mut frames, &mut out));
    }
}
