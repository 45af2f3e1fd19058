//! Writes a few frames of the gray synthetic scene and their silhouettes
//! as PGM files: `cargo run -p skelstream-source --example gray_scene --
//! MODEL OUT_DIR [BACKDROP]`, to see what the background model makes.

use skelstream_model::Model;
use skelstream_model::kinematics::Frame;
use skelstream_source::Params;
use skelstream_source::appearance::Scene;
use skelstream_source::segment::Segmenter;
use skelstream_source::synthetic::{Trajectory, radii, render};

fn pgm(path: &str, w: usize, h: usize, px: &[u8]) {
    let mut out = format!("P5\n{w} {h}\n255\n").into_bytes();
    out.extend_from_slice(px);
    std::fs::write(path, out).unwrap();
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let model = Model::load(args.get(1).map_or("arm3", |s| s.as_str())).unwrap();
    let dir = args.get(2).map_or("/tmp/gray_scene", |s| s.as_str());
    std::fs::create_dir_all(dir).unwrap();
    let (w, h) = (640, 480);
    let params = Params {
        silhouette: skelstream_source::Silhouette::Background,
        backdrop: args.get(3).cloned().unwrap_or_default(),
        noise_sigma: 8.0,
        ..Params::default()
    };
    let style = params.style();
    let mut scene = Scene::from_params(&params, w, h).unwrap();
    let mut seg = Segmenter::new(&params, w, h).unwrap();
    let traj = Trajectory::new(&model, &style, params.seed);
    let (mut q, mut r) = (vec![0.0; model.dof()], vec![0.0; model.dof()]);
    let mut frames = vec![Frame::default(); model.dof()];
    let (mut fig, mut gray, mut mask) = (vec![0u8; w * h], vec![0u8; w * h], vec![0u8; w * h]);
    // The empty scene first, as a deployment shows it.
    for t in 0..params.background.bootstrap_frames as usize {
        scene.draw(None, t, &mut gray);
        seg.segment(&gray, w, &mut mask);
    }
    let (mut draw_ns, mut seg_ns) = (0u128, 0u128);
    for t in 0..200 {
        traj.params(t, &mut q);
        radii(&model, &style, params.seed, t, &mut r);
        render(&model, &q, &r, &mut frames, &mut fig, w, h);
        let t0 = std::time::Instant::now();
        scene.draw(Some(&fig), t + 30, &mut gray);
        let t1 = std::time::Instant::now();
        let out = seg.segment(&gray, w, &mut mask);
        let t2 = std::time::Instant::now();
        draw_ns += (t1 - t0).as_nanos();
        seg_ns += (t2 - t1).as_nanos();
        if [25, 30, 35].contains(&t) {
            let wrong = fig.iter().zip(&mask).filter(|(a, b)| a != b).count();
            let fg = fig.iter().filter(|&&v| v == 1).count();
            println!("frame {t}: {out:?}; {wrong} px wrong of {fg} figure px");
            pgm(&format!("{dir}/gray{t}.pgm"), w, h, &gray);
            let vis: Vec<u8> = mask
                .iter()
                .zip(&fig)
                .map(|(&m, &f)| m * 255 - (m & !f & 1) * 128 + (f & !m & 1) * 80)
                .collect();
            pgm(&format!("{dir}/mask{t}.pgm"), w, h, &vis);
        }
    }
    println!(
        "per frame: scene {} us, segmentation {} us",
        draw_ns / 200_000,
        seg_ns / 200_000
    );
}
