//! A tracking result to its `pose` message: status, residual, parameters
//! and the effectors' positions by forward kinematics. What the tracker
//! stage writes into each loaned pose sample; allocates nothing per pose.

use skelstream_model::Model;
use skelstream_model::kinematics::{Frame, Point, forward, point};
use skelstream_protocol::{
    Head, MAX_DOF, MAX_EFFECTORS, MODEL_NAME_LEN, Pose, pose_flags, pose_status,
};
use skelstream_tracker::track::TrackResult;

/// Writes poses of one model.
pub struct PoseWriter {
    model: Model,
    name: [u8; MODEL_NAME_LEN],
    frames: Vec<Frame>,
    scale: f64,
    /// The poses written while this is set say [`pose_flags::CALIBRATING`]
    /// (the tracker stage's scale is still being gathered).
    pub calibrating: bool,
}

/// CLOCK_REALTIME − CLOCK_MONOTONIC now, ns: what moves a monotonic time
/// of this host to the wall clock.
fn realtime_offset_ns() -> i128 {
    let clock = |id| {
        let mut t = libc::timespec {
            tv_sec: 0,
            tv_nsec: 0,
        };
        // SAFETY: a valid clock id and a timespec to write into.
        unsafe { libc::clock_gettime(id, &mut t) };
        t.tv_sec as i128 * 1_000_000_000 + t.tv_nsec as i128
    };
    let mono = clock(libc::CLOCK_MONOTONIC);
    clock(libc::CLOCK_REALTIME) - mono
}

#[derive(Debug, thiserror::Error)]
#[error(
    "model {model}: {dof} parameters and {effectors} effectors exceed the pose message's {MAX_DOF} and {MAX_EFFECTORS}"
)]
pub struct TooLarge {
    pub model: String,
    pub dof: usize,
    pub effectors: usize,
}

impl PoseWriter {
    pub fn new(model: &Model) -> Result<Self, TooLarge> {
        let (dof, ne) = (model.dof(), model.effectors.len());
        if dof > MAX_DOF || ne > MAX_EFFECTORS {
            return Err(TooLarge {
                model: model.name.clone(),
                dof,
                effectors: ne,
            });
        }
        let mut name = [0u8; MODEL_NAME_LEN];
        let n = model.name.len().min(MODEL_NAME_LEN);
        name[..n].copy_from_slice(&model.name.as_bytes()[..n]);
        Ok(PoseWriter {
            model: model.clone(),
            name,
            frames: vec![Frame::default(); dof],
            scale: 1.0,
            calibrating: false,
        })
    }

    /// Writes poses of `nominal` scaled by `s` from now on (a calibrated
    /// tracker's model).
    pub fn rescale(&mut self, nominal: &Model, s: f64) {
        self.model.scale_from(nominal, s);
        self.scale = s;
    }

    /// Writes `r`, the pose of the frame of `head`, into `out` (every field).
    pub fn write(&mut self, r: &TrackResult, head: Head, out: &mut Pose) {
        let (dof, ne) = (self.model.dof(), self.model.effectors.len());
        forward(&self.model, &r.params, &mut self.frames);
        *out = Pose {
            head,
            model: self.name,
            dof: dof as u32,
            effector_count: ne as u32,
            status: if r.searching && !r.tracked {
                pose_status::SEARCHING
            } else if !r.tracked {
                pose_status::LOST
            } else if r.jump {
                pose_status::REACQUIRED
            } else {
                pose_status::TRACKED
            },
            matched_count: r.matched_effectors.iter().filter(|&&m| m).count() as u32,
            residual: r.residual,
            scale: self.scale,
            confidence: r.confidence,
            capture_realtime_ns: (head.trace.capture_ns as i128 + realtime_offset_ns()).max(0)
                as u64,
            flags: if r.cut { pose_flags::CUT } else { 0 }
                | if self.calibrating {
                    pose_flags::CALIBRATING
                } else {
                    0
                },
            _reserved: 0,
            params: [0.0; MAX_DOF],
            effectors: [[0.0; 2]; MAX_EFFECTORS],
            matched: [0; MAX_EFFECTORS],
        };
        out.params[..dof].copy_from_slice(&r.params[..dof]);
        for e in 0..ne {
            let p = point(&self.model, &self.frames, Point::Effector(e)).0;
            out.effectors[e] = [p.x, p.y];
            out.matched[e] = r.matched_effectors[e] as u8;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use skelstream_tracker::Status;

    /// A tracked result of `model` (arm2) at (0.3°, −0.5°).
    fn tracked(model: &Model) -> TrackResult {
        TrackResult {
            params: vec![0.3, -0.5],
            residual: 1.5,
            matched_effectors: vec![true; model.effectors.len()],
            matched_pivots: 0,
            tracked: true,
            jump: false,
            status: Status::Converged,
            cut: false,
            searching: false,
            confidence: 0.8,
        }
    }

    /// A tracking result becomes its pose: status from `tracked`/`jump`,
    /// the parameters, and the effector where forward kinematics puts it.
    /// Seen failing with TRACKED and REACQUIRED swapped, and with the
    /// effectors computed before `forward` (from the previous pose).
    #[test]
    fn a_result_becomes_its_pose() {
        let model = Model::preset("arm2").unwrap();
        let mut w = PoseWriter::new(&model).unwrap();
        let mut r = tracked(&model);
        let head = Head {
            seq: 9,
            ..Head::default()
        };
        // SAFETY: a Pose is plain numbers; all-zero is a valid value.
        let mut out: Pose = unsafe { std::mem::zeroed() };
        w.write(&r, head, &mut out);
        assert_eq!(out.status, pose_status::TRACKED);
        assert_eq!(out.head.seq, 9);
        assert_eq!(&out.params[..2], &[0.3, -0.5]);
        assert_eq!(out.residual, 1.5);
        let mut frames = vec![Frame::default(); 2];
        forward(&model, &r.params, &mut frames);
        let p = point(&model, &frames, Point::Effector(0)).0;
        assert_eq!(out.effectors[0], [p.x, p.y]);
        assert_eq!(out.matched_count, model.effectors.len() as u32);
        r.jump = true;
        r.params = vec![-1.0, 1.0];
        w.write(&r, head, &mut out);
        assert_eq!(out.status, pose_status::REACQUIRED);
        forward(&model, &r.params, &mut frames);
        let p = point(&model, &frames, Point::Effector(0)).0;
        assert_eq!(out.effectors[0], [p.x, p.y], "the new pose's hand");
        r.tracked = false;
        w.write(&r, head, &mut out);
        assert_eq!(out.status, pose_status::LOST);
        r.searching = true;
        w.write(&r, head, &mut out);
        assert_eq!(out.status, pose_status::SEARCHING);
    }

    /// Pose/v2's fields: the scale the writer was given, the result's
    /// confidence and cut, calibrating, and a wall-clock capture time that
    /// is the monotonic one moved to CLOCK_REALTIME (a capture 40 ms ago is
    /// 40 ms before the wall clock now, within a millisecond).
    /// Seen failing with the offset's sign turned ("capture
    /// 1797545029952828107 ns before the wall clock") and with the scale
    /// left at 1 after a rescale (1.0 against 1.25).
    #[test]
    fn a_pose_carries_its_scale_confidence_flags_and_wall_clock_time() {
        let model = Model::preset("arm2").unwrap();
        let mut w = PoseWriter::new(&model).unwrap();
        w.rescale(&model, 1.25);
        let r = TrackResult {
            cut: true,
            confidence: 0.625,
            ..tracked(&model)
        };
        let mono_now = crate::process::now_ns();
        let mut head = Head::default();
        head.trace.capture_ns = mono_now - 40_000_000;
        // SAFETY: a Pose is plain numbers; all-zero is a valid value.
        let mut out: Pose = unsafe { std::mem::zeroed() };
        w.write(&r, head, &mut out);
        assert_eq!(out.scale, 1.25);
        assert_eq!(out.confidence, 0.625);
        assert_eq!(out.flags, pose_flags::CUT);
        let wall_now = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap()
            .as_nanos() as i128;
        let before = wall_now - out.capture_realtime_ns as i128;
        assert!(
            (before - 40_000_000).abs() < 1_000_000,
            "capture {} ns before the wall clock, 40 ms expected",
            before
        );
        w.calibrating = true;
        w.write(&TrackResult { cut: false, ..r }, head, &mut out);
        assert_eq!(out.flags, pose_flags::CALIBRATING);
    }
}
