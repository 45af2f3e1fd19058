//! Gray frames to silhouettes, for one frame size: the configured
//! method ([`Silhouette`]: a fixed level, Otsu's, or the background
//! model), then the clean-up ([`crate::cleanup`]). Made once per frame
//! size; [`Segmenter::segment`] writes straight into the caller's mask
//! (the loaned sample) and allocates nothing.

use crate::background::{Background, Classified};
use crate::cleanup::{Cleaned, Cleaner};
use crate::params::{Params, Silhouette};
use crate::silhouette::{binarize, histogram, otsu};

/// What became of one gray frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Segmented {
    /// A silhouette was written.
    Mask(Cleaned),
    /// The background model learned the frame: no mask.
    Learning { left: u32 },
    /// The background model saw this much foreground (of `pixels`) and
    /// starts learning again: no mask.
    Relearn { foreground: usize, pixels: usize },
}

pub struct Segmenter {
    method: Silhouette,
    level: u8,
    invert: bool,
    width: usize,
    height: usize,
    background: Option<Background>,
    cleaner: Cleaner,
}

/// Reads an ignore mask (nonzero = ignored) at `width × height`: an image
/// of another size is resized (nearest pixel).
pub fn read_ignore_mask(path: &str, width: usize, height: usize) -> Result<Vec<u8>, String> {
    crate::images::read_gray(path, "ignore mask", width, height, false)
}

/// The clean-up of `[source.cleanup]` for `width × height` silhouettes,
/// with its ignore mask read; an ignore mask that cannot be read is an
/// error naming it.
pub fn cleaner(params: &Params, width: usize, height: usize) -> Result<Cleaner, String> {
    let ignore = match params.cleanup.ignore.as_str() {
        "" => None,
        path => Some(read_ignore_mask(path, width, height)?),
    };
    Ok(Cleaner::new(params.cleanup(), width, height, ignore))
}

/// The clean-up of the synthetic mask source's drawn silhouette, if
/// `[source.cleanup]` asks for any (the figure itself is clean: it is for
/// `boundary_noise`).
pub fn mask_cleaner(
    params: &Params,
    width: usize,
    height: usize,
) -> Result<Option<Cleaner>, String> {
    if params.cleanup().is_identity() && params.cleanup.ignore.is_empty() {
        return Ok(None);
    }
    cleaner(params, width, height).map(Some)
}

impl Segmenter {
    /// The segmentation of `width × height` gray frames by `params`; an
    /// ignore mask that cannot be read is an error naming it.
    pub fn new(params: &Params, width: usize, height: usize) -> Result<Self, String> {
        let background = (params.silhouette == Silhouette::Background)
            .then(|| Background::new(&params.background, width, height));
        Ok(Segmenter {
            method: params.silhouette,
            level: params.level(),
            invert: params.invert,
            width,
            height,
            background,
            cleaner: cleaner(params, width, height)?,
        })
    }

    /// The frame size this segmenter is for.
    pub fn size(&self) -> (usize, usize) {
        (self.width, self.height)
    }

    /// The background model, if that is the method.
    pub fn background(&self) -> Option<&Background> {
        self.background.as_ref()
    }

    /// Segments `gray` (rows `stride` apart) into `mask` (packed).
    pub fn segment(&mut self, gray: &[u8], stride: usize, mask: &mut [u8]) -> Segmented {
        let (w, h) = (self.width, self.height);
        match self.method {
            Silhouette::Threshold => binarize(gray, w, h, stride, self.level, self.invert, mask),
            Silhouette::Otsu => {
                let level = otsu(&histogram(gray, w, h, stride));
                binarize(gray, w, h, stride, level, self.invert, mask)
            }
            Silhouette::Background => {
                let bg = self.background.as_mut().expect("made for this method");
                match bg.segment(gray, stride, mask) {
                    Classified::Learning { left } => return Segmented::Learning { left },
                    Classified::Relearn { foreground } => {
                        return Segmented::Relearn {
                            foreground,
                            pixels: w * h,
                        };
                    }
                    Classified::Mask { .. } => {}
                }
            }
        }
        Segmented::Mask(self.cleaner.apply(mask))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::appearance::Scene;
    use crate::cleanup::tests::label_ref;
    use crate::synthetic::{Trajectory, radii, render};
    use skelstream_model::Model;
    use skelstream_model::kinematics::Frame;

    const W: usize = 640;
    const H: usize = 480;

    /// The stick figure over `params`' gray scene, segmented by its
    /// method after the empty scene's bootstrap: `each(t, figure, mask)`
    /// for its first `frames` frames (figure and mask `W × H`).
    fn segmented(params: &Params, frames: usize, mut each: impl FnMut(usize, &[u8], &[u8])) {
        let model = Model::load("stick-figure").unwrap();
        let style = params.style();
        let mut scene = Scene::from_params(params, W, H).unwrap();
        let mut seg = Segmenter::new(params, W, H).unwrap();
        let traj = Trajectory::new(&model, &style, params.seed);
        let (mut q, mut r) = (vec![0.0; model.dof()], vec![0.0; model.dof()]);
        let mut kin = vec![Frame::default(); model.dof()];
        let (mut fig, mut gray, mut mask) = (vec![0u8; W * H], vec![0u8; W * H], vec![0u8; W * H]);
        let empty = params.background.bootstrap_frames as usize;
        for t in 0..empty {
            scene.draw(None, t, &mut gray);
            seg.segment(&gray, W, &mut mask);
        }
        for t in 0..frames {
            traj.params(t, &mut q);
            radii(&model, &style, params.seed, t, &mut r);
            render(&model, &q, &r, &mut kin, &mut fig, W, H);
            scene.draw(Some(&fig), t + empty, &mut gray);
            assert!(matches!(
                seg.segment(&gray, W, &mut mask),
                Segmented::Mask(_)
            ));
            each(t, &fig, &mask);
        }
    }

    /// Over a long sequence the model does not drift into the subject:
    /// the figure's misses in its last 100 frames stay as few as in its
    /// first 100. Seen failing with the variance learned from every
    /// pixel inside the threshold: 3.0 % of the figure missed in the
    /// first 100 frames, 10.6 % in the last (2.3 % and 1.8 % now); in
    /// `skelstream demo` over the same photograph the track was lost at
    /// frame 410 and the stick figure at 8.6° joint RMSE (1.0° now).
    #[test]
    fn the_silhouette_does_not_wear_away_over_a_long_sequence() {
        let photo = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../bench/corpus/cameraman.png"
        );
        let params = Params {
            silhouette: Silhouette::Background,
            noise_sigma: 8.0,
            backdrop: photo.to_string(),
            ..Params::default()
        };
        let mut missed = vec![0.0; 500];
        segmented(&params, missed.len(), |t, fig, mask| {
            let figure = fig.iter().filter(|&&v| v != 0).count();
            let lost = fig
                .iter()
                .zip(mask)
                .filter(|&(&f, &m)| f != 0 && m == 0)
                .count();
            missed[t] = lost as f64 / figure as f64;
        });
        let mean = |s: &[f64]| s.iter().sum::<f64>() / s.len() as f64;
        let (first, last) = (mean(&missed[..100]), mean(&missed[400..]));
        assert!(first < 0.03, "missed in the first 100 frames: {first:.4}");
        assert!(
            last < 1.25 * first,
            "missed: first 100 frames {first:.4}, last 100 {last:.4}"
        );
    }

    /// The background method's clean-up keeps the figure's own gaps: the
    /// triangle between a forearm across the torso and its upper arm is
    /// a hole of the figure, not of the segmentation, and the skeleton
    /// needs it to see the forearm. Seen failing with holes up to 400 px
    /// filled (the default before: the stick figure's elbows at 7° over
    /// those frames, 3.8° joint RMSE against 1.0°).
    #[test]
    fn the_figures_own_holes_are_kept() {
        let (w, h) = (W, H);
        let params = Params {
            silhouette: Silhouette::Background,
            noise_sigma: 8.0,
            ..Params::default()
        };
        let (mut checked, mut kept) = (0, 0);
        segmented(&params, 240, |_, fig, mask| {
            // Holes wider than the closing fills (radius 2): their core,
            // the pixels with a 5×5 square of background about them, at
            // least 10 px. Kept: most of the core still background.
            let (labels, areas, border) = label_ref(fig, w, h, 0, false);
            let (mut core, mut open) = (vec![0usize; areas.len()], vec![0usize; areas.len()]);
            for (i, &l) in labels.iter().enumerate() {
                let (x, y) = (i % w, i / w);
                let inside = l != 0 && !border[l] && x >= 2 && y >= 2 && x + 2 < w && y + 2 < h;
                if inside
                    && (y - 2..=y + 2)
                        .all(|yy| fig[yy * w + x - 2..=yy * w + x + 2].iter().all(|&v| v == 0))
                {
                    core[l] += 1;
                    open[l] += (mask[i] == 0) as usize;
                }
            }
            for (&c, &o) in core.iter().zip(&open).filter(|(c, _)| **c >= 10) {
                checked += 1;
                kept += (2 * o >= c) as usize;
            }
        });
        assert!(checked >= 20, "the sequence has holes to check: {checked}");
        assert_eq!(kept, checked, "holes of the figure filled by the clean-up");
    }
}
