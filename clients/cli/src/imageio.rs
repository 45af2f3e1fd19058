//! Image files in and out: silhouettes from any image the `image` crate
//! reads, outputs written atomically (a temporary file renamed into place,
//! so a failure leaves no partial file behind).

use std::fs::{self, File};
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use image::{GrayImage, ImageReader};

/// How gray levels become a silhouette.
#[derive(Clone, Copy, Debug, clap::Args)]
pub struct SilhouetteArgs {
    /// Foreground = luma >= T (0-255); default: foreground = nonzero.
    #[arg(long, value_name = "T")]
    pub threshold: Option<u8>,
    /// Swap foreground and background.
    #[arg(long)]
    pub invert: bool,
}

/// A binary mask, 1 on foreground and 0 on background, row-major.
pub struct Silhouette {
    pub width: usize,
    pub height: usize,
    pub pixels: Vec<u8>,
}

/// Decodes `path` (gray or colour, taken as luma) into a silhouette.
pub fn load_silhouette(path: &Path, opts: SilhouetteArgs) -> Result<Silhouette> {
    let gray = load_luma(path)?;
    let (width, height) = (gray.width() as usize, gray.height() as usize);
    let pixels = gray
        .into_raw()
        .into_iter()
        .map(|l| {
            let fg = match opts.threshold {
                Some(t) => l >= t,
                None => l != 0,
            };
            (fg != opts.invert) as u8
        })
        .collect();
    Ok(Silhouette {
        width,
        height,
        pixels,
    })
}

pub fn load_luma(path: &Path) -> Result<GrayImage> {
    let reader = ImageReader::open(path)
        .with_context(|| format!("cannot open input {}", path.display()))?
        .with_guessed_format()
        .with_context(|| format!("cannot read input {}", path.display()))?;
    let img = reader
        .decode()
        .with_context(|| format!("cannot decode image {}", path.display()))?;
    if img.width() == 0 || img.height() == 0 {
        bail!(
            "image {} is empty ({}x{})",
            path.display(),
            img.width(),
            img.height()
        );
    }
    Ok(img.to_luma8())
}

/// Output formats chosen by extension.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FloatFormat {
    Npy,
    Tiff,
    Png,
}

impl FloatFormat {
    pub fn from_path(path: &Path) -> Result<Self> {
        let ext = path
            .extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase);
        match ext.as_deref() {
            Some("npy") => Ok(FloatFormat::Npy),
            Some("tif" | "tiff") => Ok(FloatFormat::Tiff),
            Some("png") => Ok(FloatFormat::Png),
            _ => bail!(
                "output {}: unsupported extension (expected .npy, .tiff or .png)",
                path.display()
            ),
        }
    }
}

/// Writes `path` through a temporary file in the same directory, renamed
/// into place only once `write` has succeeded.
pub fn write_atomically(
    path: &Path,
    write: impl FnOnce(&mut BufWriter<File>) -> Result<()>,
) -> Result<()> {
    let file_name = path
        .file_name()
        .with_context(|| format!("output {} is not a file name", path.display()))?;
    let mut tmp_name = std::ffi::OsString::from(".");
    tmp_name.push(file_name);
    tmp_name.push(format!(".tmp-{}", std::process::id()));
    let tmp: PathBuf = path.with_file_name(tmp_name);
    let result = (|| {
        let file = File::create(&tmp)
            .with_context(|| format!("cannot write output {}", path.display()))?;
        let mut w = BufWriter::new(file);
        write(&mut w)?;
        w.flush()
            .with_context(|| format!("cannot write output {}", path.display()))?;
        fs::rename(&tmp, path).with_context(|| format!("cannot write output {}", path.display()))
    })();
    if result.is_err() {
        let _ = fs::remove_file(&tmp);
    }
    result
}

/// Refuses an output path whose extension is not `.png`; `what` names it.
pub fn require_png(path: &Path, what: &str) -> Result<()> {
    if !path
        .extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| e.eq_ignore_ascii_case("png"))
    {
        bail!(
            "{what} {}: unsupported extension (expected .png)",
            path.display()
        );
    }
    Ok(())
}

/// Writes an image as PNG, atomically.
pub fn write_png<P>(path: &Path, img: &image::ImageBuffer<P, Vec<P::Subpixel>>) -> Result<()>
where
    P: image::PixelWithColorType,
    [P::Subpixel]: image::EncodableLayout,
{
    write_atomically(path, |out| Ok(img.write_to(out, image::ImageFormat::Png)?))
}

/// A float image in the format its extension names: `.npy` (little-endian
/// float32, shape (height, width), C order), `.tiff` (32-bit float gray), or
/// `.png` (8 bits, normalised to the largest finite value; +inf is 255).
pub fn write_float_image(path: &Path, width: usize, height: usize, data: &[f32]) -> Result<()> {
    let format = FloatFormat::from_path(path)?;
    write_atomically(path, |w| match format {
        FloatFormat::Npy => write_npy(w, width, height, data).context("writing .npy"),
        FloatFormat::Tiff => {
            let mut enc = tiff::encoder::TiffEncoder::new(w).context("writing TIFF")?;
            enc.write_image::<tiff::encoder::colortype::Gray32Float>(
                width as u32,
                height as u32,
                data,
            )
            .context("writing TIFF")
        }
        FloatFormat::Png => {
            let max = data
                .iter()
                .copied()
                .filter(|v| v.is_finite())
                .fold(0f32, f32::max);
            let scale = if max > 0.0 { 255.0 / max } else { 0.0 };
            let px: Vec<u8> = data
                .iter()
                .map(|&v| {
                    if v.is_finite() {
                        (v * scale).round() as u8
                    } else {
                        255
                    }
                })
                .collect();
            let img = GrayImage::from_raw(width as u32, height as u32, px)
                .context("image size mismatch")?;
            img.write_to(w, image::ImageFormat::Png)
                .context("writing PNG")
        }
    })
}

/// NumPy format 1.0: magic, header length, a Python dict literal padded with
/// spaces to a multiple of 64 bytes, then the raw little-endian data.
pub fn write_npy(
    w: &mut impl Write,
    width: usize,
    height: usize,
    data: &[f32],
) -> std::io::Result<()> {
    let mut header =
        format!("{{'descr': '<f4', 'fortran_order': False, 'shape': ({height}, {width}), }}");
    let unpadded = 10 + header.len() + 1;
    header.push_str(&" ".repeat((64 - unpadded % 64) % 64));
    header.push('\n');
    w.write_all(b"\x93NUMPY\x01\x00")?;
    w.write_all(&(header.len() as u16).to_le_bytes())?;
    w.write_all(header.as_bytes())?;
    for v in data {
        w.write_all(&v.to_le_bytes())?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn npy_header_is_aligned_and_parseable() {
        let mut buf = Vec::new();
        write_npy(&mut buf, 3, 2, &[0.0, 1.0, 2.0, 3.0, 4.0, f32::INFINITY]).unwrap();
        let hlen = u16::from_le_bytes([buf[8], buf[9]]) as usize;
        assert_eq!((10 + hlen) % 64, 0);
        let header = std::str::from_utf8(&buf[10..10 + hlen]).unwrap();
        assert!(header.contains("'shape': (2, 3)"), "{header}");
        assert!(header.ends_with('\n'));
        assert_eq!(buf.len(), 10 + hlen + 24);
        assert_eq!(&buf[10 + hlen + 4..10 + hlen + 8], &1f32.to_le_bytes());
    }
}
