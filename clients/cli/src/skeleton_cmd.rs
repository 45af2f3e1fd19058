//! `skelstream skeleton`: the skeleton, its graph and an overlay of an
//! image's silhouette.

use std::path::PathBuf;

use anyhow::{Result, bail};
use image::{Rgb, RgbImage};
use skelstream_distmap::{
    Mask, Method as DistMethod, Scratch as DistScratch, Spacing, distance_map,
};
use skelstream_skeleton::{Graph, Method, NodeKind, Params, Scratch, skeletonize};

use crate::distmap_cmd::repeat_timing;
use crate::draw;
use crate::imageio::{self, SilhouetteArgs};

#[derive(clap::Args)]
pub struct Args {
    /// Input image (PNG, PGM, JPEG, TIFF, ...); colour is taken as luma.
    input: PathBuf,
    /// The skeleton as an 8-bit PNG: 255 on skeleton pixels, 0 elsewhere.
    #[arg(short, long, value_name = "SKEL.png")]
    output: Option<PathBuf>,
    /// The skeleton method.
    #[arg(long, value_enum, default_value_t)]
    method: Method,
    /// Prune spurs shorter than PX pixels (0: by the relative rule only;
    /// default: `skeleton.prune_min_length` of the config, 3).
    #[arg(long, value_name = "PX", allow_negative_numbers = true)]
    prune: Option<f32>,
    /// Prune spurs shorter than K times the radius at their junction (0:
    /// off; default 1.5).
    #[arg(long, value_name = "K", allow_negative_numbers = true)]
    prune_relative: Option<f32>,
    /// Retract each end down a strand out to the outline (a bump of a
    /// ragged outline), so long as the old end lies within PX pixels of
    /// the new end's disk (0: off; default 2).
    #[arg(long, value_name = "PX", allow_negative_numbers = true)]
    prune_end: Option<f32>,
    /// Ramer–Douglas–Peucker tolerance of the polylines, in pixels
    /// (default 1).
    #[arg(long, value_name = "PX", allow_negative_numbers = true)]
    tolerance: Option<f32>,
    /// Write the skeleton graph as JSON.
    #[arg(long, value_name = "GRAPH.json")]
    graph: Option<PathBuf>,
    /// Draw the graph over the input: edges cyan; ends green, junctions
    /// red, isolated points yellow, cycle anchors magenta.
    #[arg(long, value_name = "OVERLAY.png")]
    overlay: Option<PathBuf>,
    #[command(flatten)]
    silhouette: SilhouetteArgs,
    /// Time N runs of extraction, pruning and graph (the distance map is
    /// computed once, before) and print one JSON line.
    #[arg(long, value_name = "N")]
    repeat: Option<u32>,
}

pub fn run(args: Args) -> Result<()> {
    let d = Params::default();
    let params = Params {
        method: args.method,
        prune_min_length: args.prune.unwrap_or(d.prune_min_length),
        prune_relative: args.prune_relative.unwrap_or(d.prune_relative),
        prune_end_tolerance: args.prune_end.unwrap_or(d.prune_end_tolerance),
        tolerance: args.tolerance.unwrap_or(d.tolerance),
        ..d
    };
    params.validate()?;
    if args.output.is_none()
        && args.graph.is_none()
        && args.overlay.is_none()
        && args.repeat.is_none()
    {
        bail!("missing output: give -o SKEL.png, --graph, --overlay or --repeat N");
    }
    if let Some(p) = &args.output {
        imageio::require_png(p, "output")?;
    }
    if let Some(p) = &args.overlay {
        imageio::require_png(p, "overlay")?;
    }
    if args.repeat == Some(0) {
        bail!("--repeat must be at least 1");
    }
    let sil = imageio::load_silhouette(&args.input, args.silhouette)?;
    let (w, h) = (sil.width, sil.height);
    let mask = Mask::packed(&sil.pixels, w, h)?;
    let mut dist = vec![0f32; w * h];
    distance_map(
        DistMethod::Edt,
        &mask,
        Spacing::UNIT,
        &mut dist,
        &mut DistScratch::new(),
    )?;
    let mut skel = vec![0u8; w * h];
    let mut graph = Graph::default();
    let mut scratch = Scratch::new();
    skeletonize(&mask, &dist, &params, &mut skel, &mut graph, &mut scratch)?;
    if let Some(n) = args.repeat {
        let line = repeat_timing(
            params.method.name(),
            w,
            h,
            n,
            std::time::Duration::ZERO,
            || skeletonize(&mask, &dist, &params, &mut skel, &mut graph, &mut scratch).map(|_| ()),
        )?;
        println!("{line}");
    }
    if let Some(path) = &args.output {
        let img =
            image::GrayImage::from_raw(w as u32, h as u32, skel.iter().map(|&s| s * 255).collect())
                .expect("sizes agree");
        imageio::write_png(path, &img)?;
    }
    if let Some(path) = &args.graph {
        let json = graph_json(&graph);
        imageio::write_atomically(path, |out| Ok(serde_json::to_writer(out, &json)?))?;
    }
    if let Some(path) = &args.overlay {
        let img = overlay(&imageio::load_luma(&args.input)?, &graph);
        imageio::write_png(path, &img)?;
    }
    Ok(())
}

/// `{"width", "height", "nodes": [{"id", "x", "y", "radius", "degree", "kind"}],
/// "edges": [{"a", "b", "length", "points": [[x, y, radius], ...]}]}`.
pub fn graph_json(g: &Graph) -> serde_json::Value {
    let nodes: Vec<_> = g
        .nodes
        .iter()
        .enumerate()
        .map(|(id, n)| {
            serde_json::json!({"id": id, "x": n.x, "y": n.y, "radius": n.radius, "degree": n.degree, "kind": n.kind.name()})
        })
        .collect();
    let edges: Vec<_> = g
        .edges
        .iter()
        .map(|e| {
            let pts: Vec<[f32; 3]> = g
                .edge_points(e)
                .iter()
                .map(|p| [p.x, p.y, p.radius])
                .collect();
            serde_json::json!({"a": e.a, "b": e.b, "length": e.length, "points": pts})
        })
        .collect();
    serde_json::json!({"width": g.width, "height": g.height, "nodes": nodes, "edges": edges})
}

/// The input, dimmed, with the graph drawn over it.
pub fn overlay(gray: &image::GrayImage, g: &Graph) -> RgbImage {
    let mut img = draw::dimmed(gray);
    for e in &g.edges {
        for seg in g.edge_points(e).windows(2) {
            let p = |i: usize| (seg[i].x as f64, seg[i].y as f64);
            draw::line(&mut img, p(0), p(1), Rgb([0, 220, 255]));
        }
    }
    for n in &g.nodes {
        let c = match n.kind {
            NodeKind::End => Rgb([0, 255, 0]),
            NodeKind::Junction => Rgb([255, 40, 40]),
            NodeKind::Isolated => Rgb([255, 255, 0]),
            NodeKind::Cycle => Rgb([255, 0, 255]),
        };
        draw::marker(&mut img, (n.x as f64, n.y as f64), c);
    }
    img
}
