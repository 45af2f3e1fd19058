//! Writes the benchmark corpus as PNG files (255 = foreground), for the
//! peer comparison: `masks DIR` writes `DIR/<mask>-WxH.png` for every mask
//! of `skelstream_bench::MASKS` at every size of `RESOLUTIONS`.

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
        for name in skelstream_bench::MASKS {
            let px: Vec<u8> = skelstream_bench::mask(name, w, h)
                .map_err(anyhow::Error::msg)?
                .iter()
                .map(|&p| p * 255)
                .collect();
            let path = dir.join(format!("{name}-{w}x{h}.png"));
            image::GrayImage::from_raw(w as u32, h as u32, px)
                .context("mask size")?
                .save(&path)
                .with_context(|| format!("writing {}", path.display()))?;
            println!("{}", path.display());
        }
    }
    Ok(())
}
