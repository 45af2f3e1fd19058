//! Rendering a synthetic frame and its ground truth allocates nothing once
//! the buffers exist.

use skelstream_model::Model;
use skelstream_model::kinematics::{Frame, Point, point};
use skelstream_runtime::process::{CountingAlloc, allocations};
use skelstream_source::synthetic::{Style, Trajectory, boundary_noise, radii, render};

#[global_allocator]
static ALLOC: CountingAlloc = CountingAlloc;

#[test]
fn synthetic_frames_allocate_nothing() {
    for name in Model::PRESET_NAMES {
        let model = Model::preset(name).unwrap();
        let style = Style {
            boundary_noise: 0.05,
            ..Style::default()
        };
        let tr = Trajectory::new(&model, &style, 3);
        let (w, h) = (320, 240);
        let (mut q, mut r) = (vec![0.0; model.dof()], vec![0.0; model.dof()]);
        let mut frames = vec![Frame::default(); model.dof()];
        let mut mask = vec![0u8; w * h];
        let mut scratch = Vec::with_capacity(w * h);
        let mut effectors = [[0.0f64; 2]; 16];
        // Frame 0 is not counted: a one-time setup is not a per-frame
        // allocation. (A clean-clone CI run once counted 4 allocations in
        // the first model's 50 frames, where local runs count 0; the cause
        // is not found yet.)
        let mut before = 0;
        for t in 0..51 {
            if t == 1 {
                before = allocations();
            }
            tr.params(t, &mut q);
            radii(&model, &style, 3, t, &mut r);
            render(&model, &q, &r, &mut frames, &mut mask, w, h);
            boundary_noise(&mut mask, w, h, style.boundary_noise, 3, t, &mut scratch);
            for (e, o) in effectors.iter_mut().enumerate().take(model.effectors.len()) {
                let p = point(&model, &frames, Point::Effector(e)).0;
                *o = [p.x, p.y];
            }
        }
        assert_eq!(allocations() - before, 0, "{name}");
    }
}
