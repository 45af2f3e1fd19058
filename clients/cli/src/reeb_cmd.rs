//! `skelstream reeb`: the Reeb graph of an image's silhouette under the
//! height function.

use std::path::PathBuf;

use anyhow::{Result, bail};
use image::{Rgb, RgbImage};
use skelstream_skeleton::reeb::{ReebGraph, ReebKind, reeb_graph};

use crate::draw;
use crate::imageio::{self, SilhouetteArgs};

#[derive(clap::Args)]
pub struct Args {
    /// Input image (PNG, PGM, JPEG, TIFF, ...); colour is taken as luma.
    input: PathBuf,
    /// The graph as JSON.
    #[arg(short, long, value_name = "REEB.json")]
    output: Option<PathBuf>,
    /// Draw the graph over the input: births green, deaths blue, merges
    /// red, splits yellow, arcs cyan.
    #[arg(long, value_name = "OVERLAY.png")]
    overlay: Option<PathBuf>,
    /// Collapse leaf arcs spanning fewer rows than this (0: off).
    #[arg(long, value_name = "ROWS", default_value_t = 0)]
    min_rows: usize,
    /// Collapse leaf arcs holding fewer pixels than this (0: off).
    #[arg(long, value_name = "PIXELS", default_value_t = 0)]
    min_area: usize,
    #[command(flatten)]
    silhouette: SilhouetteArgs,
}

pub fn run(args: Args) -> Result<()> {
    if args.output.is_none() && args.overlay.is_none() {
        bail!("missing output: give -o REEB.json or --overlay OVERLAY.png");
    }
    if let Some(p) = &args.overlay {
        imageio::require_png(p, "overlay")?;
    }
    let sil = imageio::load_silhouette(&args.input, args.silhouette)?;
    let mut g = reeb_graph(&sil.pixels, sil.width, sil.height)?;
    if args.min_rows > 0 || args.min_area > 0 {
        g.simplify(args.min_rows, args.min_area);
    }
    if let Some(path) = &args.output {
        let json = reeb_json(&g);
        imageio::write_atomically(path, |out| Ok(serde_json::to_writer(out, &json)?))?;
    }
    if let Some(path) = &args.overlay {
        let img = overlay(&imageio::load_luma(&args.input)?, &g);
        imageio::write_png(path, &img)?;
    }
    Ok(())
}

/// `{"nodes": [{"id", "kind", "row", "col_min", "col_max"}], "arcs": [{"a", "b", "rows", "area"}], "components", "holes"}`.
pub fn reeb_json(g: &ReebGraph) -> serde_json::Value {
    let nodes: Vec<_> = g
        .nodes
        .iter()
        .enumerate()
        .map(|(id, n)| serde_json::json!({"id": id, "kind": n.kind.name(), "row": n.row, "col_min": n.col_min, "col_max": n.col_max}))
        .collect();
    let arcs: Vec<_> = g
        .arcs
        .iter()
        .map(|a| serde_json::json!({"a": a.a, "b": a.b, "rows": a.rows, "area": a.area}))
        .collect();
    serde_json::json!({"nodes": nodes, "arcs": arcs, "components": g.components, "holes": g.holes})
}

fn overlay(gray: &image::GrayImage, g: &ReebGraph) -> RgbImage {
    let mut img = draw::dimmed(gray);
    let centre = |k: usize| {
        let n = &g.nodes[k];
        ((n.col_min + n.col_max) as f64 / 2.0, n.row as f64)
    };
    for a in &g.arcs {
        draw::line(&mut img, centre(a.a), centre(a.b), Rgb([0, 220, 255]));
    }
    for (k, n) in g.nodes.iter().enumerate() {
        let c = match n.kind {
            ReebKind::Birth => Rgb([0, 255, 0]),
            ReebKind::Death => Rgb([60, 90, 255]),
            ReebKind::Merge => Rgb([255, 40, 40]),
            ReebKind::Split => Rgb([255, 255, 0]),
        };
        draw::marker(&mut img, centre(k), c);
    }
    img
}
