//! Discrete distance maps of a binary mask.
//!
//! Convention (as in `scipy.ndimage` and OpenCV): every foreground pixel gets
//! the distance to the nearest background pixel, background pixels get 0, and
//! pixels outside the image are *not* background. A mask with no background
//! pixel at all gives `f32::INFINITY` on every foreground pixel.
//!
//! Every method writes into a caller-owned output slice and takes its working
//! memory from a caller-owned [`Scratch`], which grows on the first frame of a
//! given size and is reused afterwards: a video stream allocates nothing per
//! frame.
//!
//! | method | module | result |
//! |---|---|---|
//! | `brute-force-euclidean`, `-cityblock`, `-chessboard` | [`brute`] | exact, O(fg·bg), the reference |
//! | `cityblock`, `chessboard` | [`chamfer`] (Rosenfeld–Pfaltz masks) | exact for their metric |
//! | `chamfer-3-4`, `chamfer-5-7-11`, custom masks | [`chamfer`] | chamfer path distance / unit |
//! | `danielsson` | [`danielsson`] | Euclidean, approximate (see the module) |
//! | `edt` | [`edt`] | exact Euclidean, linear time |

pub mod brute;
pub mod chamfer;
pub mod cityblock;
pub mod danielsson;
pub mod edt;
mod helper;
mod runs;
mod scan16;

use std::fmt;
use std::str::FromStr;

pub use chamfer::{ChamferMask, ChamferStep};
pub use helper::{DEFAULT_MIN_PIXELS, Helper};

/// A binary mask: a pixel is foreground when its byte is nonzero.
#[derive(Clone, Copy, Debug)]
pub struct Mask<'a> {
    pixels: &'a [u8],
    width: usize,
    height: usize,
    stride: usize,
}

impl<'a> Mask<'a> {
    /// A mask of `height` rows of `stride` bytes, of which the first `width` are pixels.
    pub fn new(
        pixels: &'a [u8],
        width: usize,
        height: usize,
        stride: usize,
    ) -> Result<Self, DistMapError> {
        if stride < width {
            return Err(DistMapError::Stride { width, stride });
        }
        let needed = if height == 0 {
            0
        } else {
            (height - 1) * stride + width
        };
        if pixels.len() < needed {
            return Err(DistMapError::MaskTooShort {
                width,
                height,
                stride,
                len: pixels.len(),
            });
        }
        Ok(Mask {
            pixels,
            width,
            height,
            stride,
        })
    }

    /// A tightly packed mask (`stride == width`).
    pub fn packed(pixels: &'a [u8], width: usize, height: usize) -> Result<Self, DistMapError> {
        Self::new(pixels, width, height, width)
    }

    pub fn width(&self) -> usize {
        self.width
    }
    pub fn height(&self) -> usize {
        self.height
    }
    pub fn len(&self) -> usize {
        self.width * self.height
    }
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Row `y`, `width` bytes.
    #[inline]
    pub fn row(&self, y: usize) -> &'a [u8] {
        let start = y * self.stride;
        &self.pixels[start..start + self.width]
    }

    #[inline]
    pub fn is_foreground(&self, y: usize, x: usize) -> bool {
        self.pixels[y * self.stride + x] != 0
    }
}

/// Physical pixel spacing: `row` is the distance between two rows (the size
/// of a pixel along y), `col` between two columns (along x).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Spacing {
    pub row: f64,
    pub col: f64,
}

impl Spacing {
    pub const UNIT: Spacing = Spacing { row: 1.0, col: 1.0 };

    /// Validated spacing: both finite and strictly positive.
    pub fn new(row: f64, col: f64) -> Result<Self, DistMapError> {
        if !(row.is_finite() && col.is_finite() && row > 0.0 && col > 0.0) {
            return Err(DistMapError::InvalidSpacing { row, col });
        }
        Ok(Spacing { row, col })
    }

    pub fn is_unit(&self) -> bool {
        self.row == 1.0 && self.col == 1.0
    }
}

impl Default for Spacing {
    fn default() -> Self {
        Self::UNIT
    }
}

/// Every distance method, by the name the command line and the config use.
#[derive(
    Clone, Copy, Debug, PartialEq, Eq, Hash, Default, serde::Serialize, serde::Deserialize,
)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "kebab-case")]
pub enum Method {
    /// Exact Euclidean, every background pixel tried (slow: a reference).
    BruteForceEuclidean,
    /// Exact city-block (L1), every background pixel tried.
    BruteForceCityblock,
    /// Exact chessboard (L∞), every background pixel tried.
    BruteForceChessboard,
    /// City-block by separable passes (columns, then rows; `cityblock.rs`).
    Cityblock,
    /// Chessboard by two half-mask passes.
    Chessboard,
    /// Chamfer 3-4, divided by 3.
    #[serde(rename = "chamfer-3-4")]
    #[cfg_attr(feature = "clap", value(name = "chamfer-3-4"))]
    Chamfer34,
    /// Chamfer 5-7-11, divided by 5.
    #[serde(rename = "chamfer-5-7-11")]
    #[cfg_attr(feature = "clap", value(name = "chamfer-5-7-11"))]
    Chamfer5711,
    /// Danielsson's vector propagation (honours pixel spacing).
    Danielsson,
    /// Exact Euclidean in linear time (honours pixel spacing).
    #[default]
    Edt,
}

/// The distance-map stage's parameters: `[distmap]` of the pipeline config.
#[derive(Clone, Copy, Debug, PartialEq, Default, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Params {
    pub method: Method,
    /// The stage's time per frame, µs (received → published): a frame
    /// over it counts in the stage's `over_budget` (0: no budget).
    pub budget_us: u64,
    /// Threads of the stage: 1, or 2 to split `edt`'s row pass with a
    /// helper thread on the CPU before the stage's (the other methods use
    /// one); 0 (the default): 2 when no stage runs on that CPU
    /// (`skelstream_runtime::config::default_distmap_threads`).
    pub threads: u8,
}

impl Params {
    /// Checks every field; the error names it.
    pub fn validate(&self) -> Result<(), ParamError> {
        if self.threads > 2 {
            return Err(ParamError {
                field: "threads",
                why: format!(
                    "{} is not 0 (chosen from the stages' CPUs), 1 or 2",
                    self.threads
                ),
            });
        }
        Ok(())
    }
}

/// A parameter that [`Params::validate`] refused.
#[derive(Debug, thiserror::Error, PartialEq)]
#[error("{field}: {why}")]
pub struct ParamError {
    pub field: &'static str,
    pub why: String,
}

impl Method {
    pub const ALL: [Method; 9] = [
        Method::BruteForceEuclidean,
        Method::BruteForceCityblock,
        Method::BruteForceChessboard,
        Method::Cityblock,
        Method::Chessboard,
        Method::Chamfer34,
        Method::Chamfer5711,
        Method::Danielsson,
        Method::Edt,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Method::BruteForceEuclidean => "brute-force-euclidean",
            Method::BruteForceCityblock => "brute-force-cityblock",
            Method::BruteForceChessboard => "brute-force-chessboard",
            Method::Cityblock => "cityblock",
            Method::Chessboard => "chessboard",
            Method::Chamfer34 => "chamfer-3-4",
            Method::Chamfer5711 => "chamfer-5-7-11",
            Method::Danielsson => "danielsson",
            Method::Edt => "edt",
        }
    }

    /// Whether the method honours an anisotropic [`Spacing`].
    pub fn supports_spacing(self) -> bool {
        matches!(
            self,
            Method::BruteForceEuclidean | Method::Danielsson | Method::Edt
        )
    }
}

impl fmt::Display for Method {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Method {
    type Err = DistMapError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Method::ALL
            .into_iter()
            .find(|m| m.name() == s)
            .ok_or_else(|| DistMapError::UnknownMethod(s.to_string()))
    }
}

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum DistMapError {
    #[error(
        "unknown distance method `{0}` (expected one of: brute-force-euclidean, brute-force-cityblock, brute-force-chessboard, cityblock, chessboard, chamfer-3-4, chamfer-5-7-11, danielsson, edt)"
    )]
    UnknownMethod(String),
    #[error("invalid pixel spacing {row},{col}: both must be finite and > 0")]
    InvalidSpacing { row: f64, col: f64 },
    #[error(
        "method `{0}` does not support anisotropic spacing (only edt, danielsson and brute-force-euclidean do)"
    )]
    SpacingNotSupported(Method),
    #[error("output buffer holds {got} values, the {width}x{height} mask needs {needed}")]
    OutputSize {
        width: usize,
        height: usize,
        needed: usize,
        got: usize,
    },
    #[error("mask stride {stride} is smaller than its width {width}")]
    Stride { width: usize, stride: usize },
    #[error("mask buffer of {len} bytes is too short for {width}x{height} with stride {stride}")]
    MaskTooShort {
        width: usize,
        height: usize,
        stride: usize,
        len: usize,
    },
    #[error("invalid chamfer mask: {0}")]
    InvalidChamferMask(String),
    #[error("image of {width}x{height} is too large for this method (at most {max} pixels a side)")]
    TooLarge {
        width: usize,
        height: usize,
        max: usize,
    },
}

/// Working memory reused from frame to frame. It grows to the largest frame
/// seen and never shrinks.
#[derive(Default, Debug)]
pub struct Scratch {
    pub(crate) u8_a: Vec<u8>,
    pub(crate) u16_a: Vec<u16>,
    pub(crate) u16_b: Vec<u16>,
    pub(crate) u32_a: Vec<u32>,
    pub(crate) u32_b: Vec<u32>,
    pub(crate) u32_c: Vec<u32>,
    pub(crate) f32_a: Vec<f32>,
    pub(crate) f64_a: Vec<f64>,
    pub(crate) f64_b: Vec<f64>,
    pub(crate) usize_a: Vec<usize>,
    pub(crate) usize_b: Vec<usize>,
    pub(crate) vec2: Vec<[i32; 2]>,
    pub(crate) f64x2: Vec<[f64; 2]>,
}

impl Scratch {
    pub fn new() -> Self {
        Self::default()
    }

    /// Bytes currently held.
    pub fn capacity_bytes(&self) -> usize {
        self.u8_a.capacity()
            + (self.u16_a.capacity() + self.u16_b.capacity()) * 2
            + self.u32_a.capacity() * 4
            + self.u32_b.capacity() * 4
            + self.u32_c.capacity() * 4
            + self.f32_a.capacity() * 4
            + self.f64_a.capacity() * 8
            + self.f64_b.capacity() * 8
            + (self.usize_a.capacity() + self.usize_b.capacity()) * std::mem::size_of::<usize>()
            + self.vec2.capacity() * 8
            + self.f64x2.capacity() * 16
    }
}

/// Resizes `v` to `n` elements, reusing its allocation when it is big enough.
#[inline]
pub(crate) fn ensure<T: Copy>(v: &mut Vec<T>, n: usize, fill: T) -> &mut [T] {
    if v.len() < n {
        v.resize(n, fill);
    }
    &mut v[..n]
}

pub(crate) fn check_output(mask: &Mask, len: usize) -> Result<(), DistMapError> {
    if len != mask.len() {
        return Err(DistMapError::OutputSize {
            width: mask.width,
            height: mask.height,
            needed: mask.len(),
            got: len,
        });
    }
    Ok(())
}

/// Computes the distance map of `mask` with `method` into `out` (row-major,
/// `width * height` values).
///
/// `spacing` must be [`Spacing::UNIT`] for the methods that do not support it
/// (see [`Method::supports_spacing`]).
pub fn distance_map(
    method: Method,
    mask: &Mask,
    spacing: Spacing,
    out: &mut [f32],
    scratch: &mut Scratch,
) -> Result<(), DistMapError> {
    distance_map_with(method, mask, spacing, out, scratch, None)
}

/// [`distance_map`], with a second thread: `edt` splits its row pass
/// between this thread and `helper` (the same result); the other methods
/// run on this thread alone.
pub fn distance_map_with(
    method: Method,
    mask: &Mask,
    spacing: Spacing,
    out: &mut [f32],
    scratch: &mut Scratch,
    helper: Option<&mut Helper>,
) -> Result<(), DistMapError> {
    check_output(mask, out.len())?;
    Spacing::new(spacing.row, spacing.col)?;
    if !spacing.is_unit() && !method.supports_spacing() {
        return Err(DistMapError::SpacingNotSupported(method));
    }
    match method {
        Method::BruteForceEuclidean => brute::euclidean(mask, spacing, out, scratch),
        Method::BruteForceCityblock => brute::cityblock(mask, out, scratch),
        Method::BruteForceChessboard => brute::chessboard(mask, out, scratch),
        Method::Cityblock => cityblock::distance(mask, out, scratch),
        Method::Chessboard => chamfer::distance(mask, &ChamferMask::chessboard(), out, scratch),
        Method::Chamfer34 => chamfer::distance(mask, &ChamferMask::chamfer_3_4(), out, scratch),
        Method::Chamfer5711 => {
            chamfer::distance(mask, &ChamferMask::chamfer_5_7_11(), out, scratch)
        }
        Method::Danielsson => danielsson::distance(mask, spacing, out, scratch),
        Method::Edt => edt::distance_with(mask, spacing, out, scratch, helper),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn method_names_round_trip() {
        for m in Method::ALL {
            assert_eq!(m.name().parse::<Method>().unwrap(), m);
        }
        assert!(matches!(
            "euclid".parse::<Method>(),
            Err(DistMapError::UnknownMethod(_))
        ));
    }

    #[test]
    fn rejects_bad_spacing_and_sizes() {
        let px = [1u8; 6];
        let mask = Mask::packed(&px, 3, 2).unwrap();
        let mut out = vec![0f32; 6];
        let mut s = Scratch::new();
        for (r, c) in [
            (0.0, 1.0),
            (1.0, -1.0),
            (f64::NAN, 1.0),
            (1.0, f64::INFINITY),
        ] {
            let err = distance_map(
                Method::Edt,
                &mask,
                Spacing { row: r, col: c },
                &mut out,
                &mut s,
            );
            assert!(
                matches!(err, Err(DistMapError::InvalidSpacing { .. })),
                "{r},{c}"
            );
        }
        let err = distance_map(
            Method::Chamfer34,
            &mask,
            Spacing { row: 2.0, col: 1.0 },
            &mut out,
            &mut s,
        );
        assert_eq!(
            err,
            Err(DistMapError::SpacingNotSupported(Method::Chamfer34))
        );
        let err = distance_map(Method::Edt, &mask, Spacing::UNIT, &mut out[..5], &mut s);
        assert!(matches!(
            err,
            Err(DistMapError::OutputSize {
                needed: 6,
                got: 5,
                ..
            })
        ));
        assert!(Mask::packed(&px, 4, 2).is_err());
        assert!(Mask::new(&px, 3, 2, 2).is_err());
    }

    #[test]
    fn all_foreground_is_infinite_and_empty_mask_is_zero() {
        let mut s = Scratch::new();
        for m in Method::ALL {
            let full = [1u8; 12];
            let mask = Mask::packed(&full, 4, 3).unwrap();
            let mut out = vec![0f32; 12];
            distance_map(m, &mask, Spacing::UNIT, &mut out, &mut s).unwrap();
            assert!(out.iter().all(|v| *v == f32::INFINITY), "{m}: {out:?}");
            let empty = [0u8; 12];
            let mask = Mask::packed(&empty, 4, 3).unwrap();
            distance_map(m, &mask, Spacing::UNIT, &mut out, &mut s).unwrap();
            assert!(out.iter().all(|v| *v == 0.0), "{m}");
            let mask = Mask::packed(&[], 0, 0).unwrap();
            distance_map(m, &mask, Spacing::UNIT, &mut [], &mut s).unwrap();
        }
    }

    #[test]
    fn strided_masks_ignore_padding() {
        // 3x2 mask inside rows of 5 bytes; padding bytes are garbage.
        let px = [1, 1, 0, 9, 9, 1, 1, 1, 9, 9];
        let strided = Mask::new(&px, 3, 2, 5).unwrap();
        let packed_px = [1, 1, 0, 1, 1, 1];
        let packed = Mask::packed(&packed_px, 3, 2).unwrap();
        let mut s = Scratch::new();
        for m in Method::ALL {
            let mut a = vec![0f32; 6];
            let mut b = vec![0f32; 6];
            distance_map(m, &strided, Spacing::UNIT, &mut a, &mut s).unwrap();
            distance_map(m, &packed, Spacing::UNIT, &mut b, &mut s).unwrap();
            assert_eq!(a, b, "{m}");
        }
    }
}
