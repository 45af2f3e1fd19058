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

impl Segmenter {
    /// The segmentation of `width × height` gray frames by `params`; an
    /// ignore mask that cannot be read is an error naming it.
    pub fn new(params: &Params, width: usize, height: usize) -> Result<Self, String> {
        let ignore = match params.cleanup.ignore.as_str() {
            "" => None,
            path => Some(read_ignore_mask(path, width, height)?),
        };
        let background = (params.silhouette == Silhouette::Background)
            .then(|| Background::new(&params.background, width, height));
        Ok(Segmenter {
            method: params.silhouette,
            level: params.level(),
            invert: params.invert,
            width,
            height,
            background,
            cleaner: Cleaner::new(params.cleanup(), width, height, ignore),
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
