//! Writes the benchmark silhouettes as PNG files (255 = foreground), for the
//! peer comparison: `masks DIR` writes `DIR/figure-WxH.png`.

use std::path::PathBuf;

use anyhow::{Context, Result};

fn main() -> Result<()> {
    let dir = PathBuf::from(
        std::env::args()
            .nth(1)
            .unwrap_or_else(|| "bench/out".into()),
    );
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    for (w, h) in skelstream_bench::RESOLUTIONS {
        let px: Vec<u8> = skelstream_bench::stick_figure(w, h)
            .iter()
            .map(|&p| p * 255)
            .collect();
        let path = dir.join(format!("figure-{w}x{h}.png"));
        image::GrayImage::from_raw(w as u32, h as u32, px)
            .context("mask size")?
            .save(&path)
            .with_context(|| format!("writing {}", path.display()))?;
        println!("{}", path.display());
    }
    Ok(())
}
