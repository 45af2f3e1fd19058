//! The source stage's parameters: `[source]` of the pipeline config, with
//! their defaults and their validation.

use serde::{Deserialize, Serialize};

/// Where frames come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "lowercase")]
pub enum SourceKind {
    /// A model rendered along a trajectory, with its ground truth.
    #[default]
    Synthetic,
    /// An image sequence (a directory or a file pattern).
    Images,
    /// YUV4MPEG2 video on standard input (e.g. from ffmpeg).
    Y4m,
}

/// A gray level, or "otsu".
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum Threshold {
    Level(u8),
    Named(String),
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Params {
    pub kind: SourceKind,
    /// Seed of the synthetic trajectory and limb widths.
    pub seed: u64,
    /// Synthetic: limb radius at rest (px), relative width breathing, and
    /// the probability of flipping an outline pixel.
    pub radius: f64,
    pub width_variation: f64,
    pub boundary_noise: f64,
    /// Images: a directory, or a file pattern with `*` and `?` in its last
    /// component; read in name order.
    pub path: String,
    /// Images: start again after the last file.
    pub looped: bool,
    /// Gray frames to silhouette: foreground is brighter than the
    /// threshold (a level 0–255, or "otsu"), or darker with `invert`.
    pub threshold: Threshold,
    pub invert: bool,
    /// y4m: hold the input to `pipeline.fps` instead of its own rate.
    pub pace: bool,
    /// y4m: the stream's header line, when the launcher has read it from
    /// stdin to size the pipeline (the source then reads the frames that
    /// follow); empty: the source reads the header itself.
    pub stream_header: String,
}

impl Default for Params {
    /// The synthetic figure in its default style (one default: `Style`'s).
    fn default() -> Self {
        let style = crate::synthetic::Style::default();
        Params {
            kind: SourceKind::Synthetic,
            seed: 42,
            radius: style.radius,
            width_variation: style.width_variation,
            boundary_noise: style.boundary_noise,
            path: String::new(),
            looped: false,
            threshold: Threshold::Named("otsu".into()),
            invert: false,
            pace: false,
            stream_header: String::new(),
        }
    }
}

/// A parameter out of its range: the field, as written in the config, and why.
#[derive(Debug, thiserror::Error, PartialEq)]
#[error("`{field}`: {why}")]
pub struct InvalidParam {
    pub field: &'static str,
    pub why: String,
}

impl Params {
    /// The fixed threshold, or None for Otsu.
    pub fn level(&self) -> Option<u8> {
        match self.threshold {
            Threshold::Level(l) => Some(l),
            Threshold::Named(_) => None,
        }
    }

    /// The synthetic figure's drawing style.
    pub fn style(&self) -> crate::synthetic::Style {
        crate::synthetic::Style {
            radius: self.radius,
            width_variation: self.width_variation,
            boundary_noise: self.boundary_noise,
            ..crate::synthetic::Style::default()
        }
    }

    /// Checks every value; an images source also lists its files.
    pub fn validate(&self) -> Result<(), InvalidParam> {
        let bad = |field, why: String| Err(InvalidParam { field, why });
        for (field, v, lo, hi) in [
            ("radius", self.radius, 0.5, 1000.0),
            ("width_variation", self.width_variation, 0.0, 0.9),
            ("boundary_noise", self.boundary_noise, 0.0, 1.0),
        ] {
            if !(v.is_finite() && v >= lo && v <= hi) {
                return bad(field, format!("{v} must be finite and in [{lo}, {hi}]"));
            }
        }
        if let Threshold::Named(n) = &self.threshold
            && n != "otsu"
        {
            return bad(
                "threshold",
                format!("{n:?}: expected a level 0-255 or \"otsu\""),
            );
        }
        if !self.stream_header.is_empty()
            && let Err(e) = crate::y4m::parse_header(self.stream_header.as_bytes())
        {
            return bad("stream_header", e.to_string());
        }
        if self.kind == SourceKind::Images {
            if self.path.is_empty() {
                return bad(
                    "path",
                    "the images source needs a directory or a file pattern".into(),
                );
            }
            if let Err(why) = crate::images::list(&self.path) {
                return bad("path", why);
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn validation_names_the_field() {
        let p = Params {
            radius: f64::NAN,
            ..Params::default()
        };
        assert_eq!(p.validate().unwrap_err().field, "radius");
        let p = Params {
            kind: SourceKind::Images,
            ..Params::default()
        };
        assert_eq!(p.validate().unwrap_err().field, "path");
        let p = Params {
            threshold: Threshold::Named("mean".into()),
            ..Params::default()
        };
        assert_eq!(p.validate().unwrap_err().field, "threshold");
        Params::default().validate().unwrap();
    }
}
