//! `skelstream-tracker`: the IK tracker process. It takes the newest
//! skeleton message, checks and reads it into a reused graph, fits the
//! model from the previous pose, and publishes the pose, with the
//! end-to-end latency (capture to pose) in its metrics.

use std::process::ExitCode;

use skelstream_model::Model;
use skelstream_model::kinematics::{Frame, Point, forward, point};
use skelstream_protocol::{
    MAX_DOF, MAX_EFFECTORS, MODEL_NAME_LEN, Pose, StageId, Topic, pose_status,
};
use skelstream_runtime::Stage;
use skelstream_runtime::ipc::notify;
use skelstream_runtime::process::{CountingAlloc, now_ns};
use skelstream_runtime::skeleton_message::read_skeleton;
use skelstream_skeleton::Graph;
use skelstream_tracker::track::Tracker;
use skelstream_tracker::{Config, Solver};

#[global_allocator]
static ALLOC: CountingAlloc = CountingAlloc;

fn main() -> ExitCode {
    skelstream_runtime::stage::main(StageId::Tracker, run)
}

fn run(stage: &mut Stage) -> anyhow::Result<()> {
    let model = Model::load(&stage.config.pipeline.model)?;
    let (dof, ne) = (model.dof(), model.effectors.len());
    anyhow::ensure!(
        dof <= MAX_DOF && ne <= MAX_EFFECTORS,
        "model {}: {dof} parameters and {ne} effectors exceed the pose message's {MAX_DOF} and {MAX_EFFECTORS}",
        model.name
    );
    let mut name = [0u8; MODEL_NAME_LEN];
    let n = model.name.len().min(MODEL_NAME_LEN);
    name[..n].copy_from_slice(&model.name.as_bytes()[..n]);
    let track_config = stage.config.tracker;
    let mut tracker = Tracker::new(Solver::new(model.clone(), Config::default()), track_config);
    let skel_service = stage.ipc.skeleton()?;
    let input = stage.ipc.subscriber(&skel_service)?;
    let listener = stage.ipc.listener(Topic::Skeleton)?;
    let pose_service = stage.ipc.pose()?;
    let output = stage.ipc.publisher(&pose_service)?;
    let notifier = stage.ipc.notifier(Topic::Pose)?;
    let mut graph = Graph::default();
    let mut frames = vec![Frame::default(); dof];
    stage.serve(&listener, |stage| {
        let Some(msg) = skelstream_runtime::latest!(input, stage) else {
            return;
        };
        let received_ns = now_ns();
        let mut head = msg.head;
        stage.stats.input(head.index);
        if let Err(e) = read_skeleton(&msg, &mut graph) {
            return stage.refuse(format_args!("{e}"));
        }
        drop(msg);
        let r = tracker.track(&graph);
        forward(&model, &r.params, &mut frames);
        let mut pose = Pose {
            head,
            model: name,
            dof: dof as u32,
            effector_count: ne as u32,
            status: if !r.tracked {
                pose_status::LOST
            } else if r.jump {
                pose_status::REACQUIRED
            } else {
                pose_status::TRACKED
            },
            matched_count: r.matched_effectors.iter().filter(|&&m| m).count() as u32,
            residual: r.residual,
            params: [0.0; MAX_DOF],
            effectors: [[0.0; 2]; MAX_EFFECTORS],
            matched: [0; MAX_EFFECTORS],
        };
        pose.params[..dof].copy_from_slice(&r.params);
        for e in 0..ne {
            let p = point(&model, &frames, Point::Effector(e)).0;
            pose.effectors[e] = [p.x, p.y];
            pose.matched[e] = r.matched_effectors[e] as u8;
        }
        head.index = stage.stats.published;
        head.trace.stages[StageId::Tracker.index()].received_ns = received_ns;
        let published_ns = now_ns();
        head.trace.stages[StageId::Tracker.index()].published_ns = published_ns;
        pose.head = head;
        match output.send_copy(pose) {
            Ok(_) => {
                notify(&notifier);
                stage
                    .stats
                    .published(&head.trace, received_ns, published_ns);
            }
            Err(e) => stage.refuse(format_args!("send: {e:?}")),
        }
    });
    Ok(())
}
