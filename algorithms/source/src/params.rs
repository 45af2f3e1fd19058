//! The source stage's parameters: `[source]` of the pipeline config, with
//! their defaults and their validation.

use serde::{Deserialize, Serialize};

use crate::background::BackgroundParams;
use crate::cleanup::Cleanup;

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

/// How gray frames become silhouettes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "lowercase")]
pub enum Silhouette {
    /// Foreground above the fixed `threshold` (below it with `invert`).
    Threshold,
    /// Otsu's level of each frame, then as `threshold`.
    #[default]
    Otsu,
    /// The per-pixel background model of a fixed camera
    /// (`[source.background]`).
    Background,
}

/// How synthetic frames look.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "lowercase")]
pub enum Appearance {
    /// The silhouette itself (a MASK8 frame, no segmentation).
    #[default]
    Mask,
    /// A camera's view: the figure textured over a background, with
    /// sensor noise, an illumination drift and a soft shadow, segmented
    /// by the configured `silhouette` method.
    Gray,
}

/// How the synthetic figure moves.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "lowercase")]
pub enum Motion {
    /// Each joint a sum of two sines drawn from the seed, inside its
    /// limits.
    #[default]
    Sines,
    /// The stick figure's limbs crossing on purpose: arms crossed, a clap
    /// above the head, a step across, arms crossed with the legs together
    /// ([`crate::synthetic::Trajectory::crossing`]).
    Crossing,
}

/// The fixed threshold: a gray level. (A string is read only to refuse
/// the older `threshold = "otsu"` with a pointer to `silhouette`.)
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum Threshold {
    Level(u8),
    Named(String),
}

/// The clean-up of gray sources' silhouettes (`[source.cleanup]`); an
/// absent key takes the method's default: nothing for `threshold` and
/// `otsu` (the mask as thresholded), [`CleanupParams::BACKGROUND`] for
/// `background`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CleanupParams {
    pub open_radius: Option<u32>,
    pub close_radius: Option<u32>,
    pub median_radius: Option<u32>,
    pub max_hole_area: Option<u32>,
    pub min_area: Option<u32>,
    pub keep: Option<crate::cleanup::Keep>,
    /// An image of pixels to ignore (nonzero: never foreground), for a
    /// fixed camera; resized to the frame if its size differs.
    pub ignore: String,
}

impl CleanupParams {
    /// The background method's clean-up: gaps of up to 5 px closed, then
    /// specks, hairs and lumps thinner than 5 px opened away, the outline
    /// smoothed by a 5×5 median, holes up to 100 px filled, components
    /// under 200 px removed. (The median: cloth like the background at
    /// the edge leaves one-pixel ledges and notches on the outline, on
    /// one side of a limb and not the other, that shift its skeleton;
    /// `skelstream demo --appearance gray --noise-sigma 8 --calibrate`
    /// over the texture went from 0.414° to 0.295° joint RMSE on arm2,
    /// 0.789° to 0.532° on arm3, 1.528° to 1.198° on arm6 with radius 2.
    /// Radius 3 did a little better on the arms but filled the gap
    /// between the stick figure's forearm and its torso over a
    /// photograph: 1.03° to 1.15° where radius 2 gave 0.97°. An opening of
    /// radius 1 left lumps on the outline that the skeleton followed:
    /// arm3 over a texture with noise σ 8 went from 11.8° to 1.2° joint
    /// RMSE with radius 2. Holes up to 400 px filled the figure's own
    /// gaps, the triangle between a forearm across the torso and its
    /// upper arm: the stick figure over a texture at 3.8° joint RMSE
    /// against 1.0° with 100.)
    pub const BACKGROUND: Cleanup = Cleanup {
        open_radius: 2,
        close_radius: 2,
        median_radius: 2,
        max_hole_area: 100,
        min_area: 200,
        keep: crate::cleanup::Keep::All,
    };
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Params {
    pub kind: SourceKind,
    /// Seed of the synthetic trajectory and limb widths.
    pub seed: u64,
    /// Synthetic: the figure drawn this many times the model's size (its
    /// links and limb widths, about the model's base), as a subject of
    /// unknown size (`[tracker] calibrate` estimates it).
    pub scale: f64,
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
    /// Gray frames to silhouettes: by a fixed `threshold`, Otsu's, or
    /// the background model; foreground is brighter than the level, or
    /// darker with `invert` (threshold and otsu).
    pub silhouette: Silhouette,
    pub threshold: Threshold,
    pub invert: bool,
    /// The background model (`silhouette = "background"`).
    pub background: BackgroundParams,
    /// The clean-up of gray sources' silhouettes.
    pub cleanup: CleanupParams,
    /// Synthetic: the silhouette itself, or a camera's gray view of it.
    pub appearance: Appearance,
    /// Synthetic: the sines of the seed, or the stick figure's limbs
    /// crossing on purpose (a model without its joints is refused).
    pub motion: Motion,
    /// Synthetic gray: the background image (empty: a texture drawn from
    /// the seed), resized to the frame.
    pub backdrop: String,
    /// Synthetic gray: Gaussian sensor noise (gray levels), the relative
    /// amplitude of a slow global illumination drift, the darkening of the
    /// soft shadow under the figure (0: none).
    pub noise_sigma: f64,
    pub illumination_drift: f64,
    pub shadow: f64,
    /// Synthetic gray: frames of the empty scene before the figure
    /// enters (the trajectory starts after them).
    pub empty_frames: u32,
    /// The stage's time per frame, µs (received → published): a frame
    /// over it counts in the stage's `over_budget` (0: no budget).
    pub budget_us: u64,
    /// y4m: hold the input to `pipeline.fps` instead of its own rate.
    pub pace: bool,
    /// y4m: the input runs at its own rate (a camera, a network stream,
    /// `ffmpeg -re`), so the frames it queued while the pipeline started
    /// are stale: those that arrive back to back (within a quarter of the
    /// stream's frame period of the next) before the first is published
    /// are skipped and counted (`frames.skipped_at_start`), and the
    /// pipeline starts on a live frame. Off: every frame of the input is
    /// published (a file processed as fast as it decodes).
    pub live: bool,
    /// Publish each gray frame on the `camera` topic beside its
    /// silhouette (same `seq`), for `record` and `viewer` to draw over
    /// (gray sources only).
    pub publish_gray: bool,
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
            scale: 1.0,
            radius: style.radius,
            width_variation: style.width_variation,
            boundary_noise: style.boundary_noise,
            path: String::new(),
            looped: false,
            silhouette: Silhouette::Otsu,
            threshold: Threshold::Level(128),
            invert: false,
            background: BackgroundParams::default(),
            cleanup: CleanupParams::default(),
            appearance: Appearance::Mask,
            motion: Motion::Sines,
            backdrop: String::new(),
            noise_sigma: 4.0,
            illumination_drift: 0.1,
            shadow: 0.35,
            empty_frames: 0,
            budget_us: 0,
            pace: false,
            live: false,
            publish_gray: false,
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
    /// The fixed threshold (valid params hold a level).
    pub fn level(&self) -> u8 {
        match self.threshold {
            Threshold::Level(l) => l,
            Threshold::Named(_) => 128,
        }
    }

    /// The clean-up, absent keys taken from the method's default.
    pub fn cleanup(&self) -> Cleanup {
        let d = match self.silhouette {
            Silhouette::Background => CleanupParams::BACKGROUND,
            _ => Cleanup::default(),
        };
        let c = &self.cleanup;
        Cleanup {
            open_radius: c.open_radius.unwrap_or(d.open_radius),
            close_radius: c.close_radius.unwrap_or(d.close_radius),
            median_radius: c.median_radius.unwrap_or(d.median_radius),
            max_hole_area: c.max_hole_area.unwrap_or(d.max_hole_area),
            min_area: c.min_area.unwrap_or(d.min_area),
            keep: c.keep.unwrap_or(d.keep),
        }
    }

    /// Whether frames reach the pipeline as gray images to segment.
    pub fn is_gray(&self) -> bool {
        self.kind != SourceKind::Synthetic || self.appearance == Appearance::Gray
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
            ("scale", self.scale, 0.1, 10.0),
            ("width_variation", self.width_variation, 0.0, 0.9),
            ("boundary_noise", self.boundary_noise, 0.0, 1.0),
        ] {
            if !(v.is_finite() && v >= lo && v <= hi) {
                return bad(field, format!("{v} must be finite and in [{lo}, {hi}]"));
            }
        }
        for (field, v, lo, hi) in [
            ("noise_sigma", self.noise_sigma, 0.0, 64.0),
            ("illumination_drift", self.illumination_drift, 0.0, 0.5),
            ("shadow", self.shadow, 0.0, 0.9),
        ] {
            if !(v.is_finite() && v >= lo && v <= hi) {
                return bad(field, format!("{v} must be finite and in [{lo}, {hi}]"));
            }
        }
        if self.publish_gray && !self.is_gray() {
            return bad(
                "publish_gray",
                "the synthetic source draws no gray frame with appearance = \"mask\": set appearance = \"gray\", or read a y4m or images source".into(),
            );
        }
        match &self.threshold {
            Threshold::Named(n) if n == "otsu" => {
                return bad(
                    "threshold",
                    "\"otsu\" is now a method: write `silhouette = \"otsu\"` (threshold is a level 0-255, used by `silhouette = \"threshold\"`)".into(),
                );
            }
            Threshold::Named(n) => {
                return bad("threshold", format!("{n:?}: expected a level 0-255"));
            }
            Threshold::Level(_) => {}
        }
        if let Err((field, why)) = self.background.check() {
            return Err(InvalidParam { field, why });
        }
        let c = self.cleanup();
        for (field, v, hi) in [
            ("cleanup.open_radius", c.open_radius, 16),
            ("cleanup.close_radius", c.close_radius, 16),
            (
                "cleanup.median_radius",
                c.median_radius,
                crate::cleanup::MAX_MEDIAN_RADIUS,
            ),
        ] {
            if v > hi {
                return bad(field, format!("{v} must be at most {hi}"));
            }
        }
        for (field, path) in [
            ("cleanup.ignore", &self.cleanup.ignore),
            ("backdrop", &self.backdrop),
        ] {
            if !path.is_empty()
                && let Err(e) = image::ImageReader::open(path)
                    .and_then(|r| r.with_guessed_format())
                    .map_err(|e| e.to_string())
                    .and_then(|r| r.into_dimensions().map_err(|e| e.to_string()))
            {
                return bad(field, format!("{path}: {e}"));
            }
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
        let p = Params {
            threshold: Threshold::Named("otsu".into()),
            ..Params::default()
        };
        let e = p.validate().unwrap_err();
        assert!(e.why.contains("silhouette = \"otsu\""), "{e}");
        let p = Params {
            background: BackgroundParams {
                learning_rate: 2.0,
                ..BackgroundParams::default()
            },
            ..Params::default()
        };
        assert_eq!(p.validate().unwrap_err().field, "background.learning_rate");
        let p = Params {
            cleanup: CleanupParams {
                ignore: "/nonexistent/ignore.png".into(),
                ..CleanupParams::default()
            },
            ..Params::default()
        };
        let e = p.validate().unwrap_err();
        assert_eq!(e.field, "cleanup.ignore");
        assert!(e.why.contains("/nonexistent/ignore.png"), "{e}");
        let p = Params {
            noise_sigma: -1.0,
            ..Params::default()
        };
        assert_eq!(p.validate().unwrap_err().field, "noise_sigma");
        Params::default().validate().unwrap();
    }
}
