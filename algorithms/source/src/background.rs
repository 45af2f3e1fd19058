//! A per-pixel statistical background model for a fixed camera: one
//! running Gaussian per pixel (mean and variance of its gray level),
//! bootstrapped from the per-pixel median of the first frames, with a
//! global gain for illumination changes and a brightness-ratio test for
//! soft shadows. Every buffer is made by [`Background::new`];
//! [`Background::segment`] allocates nothing.
//!
//! A pixel x is foreground when |x − g·μ| > k·σ (g: the frame's gain
//! against the model, the median of x/μ over a sparse grid), unless it is
//! a shadow: darker than g·μ, but not darker than `shadow_ratio`·g·μ by
//! more than k·σ (its noise). Only
//! pixels classed as background (not shadows, not foreground) are
//! learned, at `learning_rate`: a subject that stands still is never
//! absorbed. The variance learns from those within 2σ alone, their
//! squares scaled to undo the truncation (see `VAR_GATE_SIGMAS`).
//! σ never falls below `min_sigma` (the sensor's noise floor).

/// The model's parameters (`[source.background]`).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BackgroundParams {
    /// Frames whose per-pixel median starts the model; they are learned,
    /// not published. A deployment usually shows the empty scene first;
    /// where the subject is in view and moves, the median ignores it.
    pub bootstrap_frames: u32,
    /// Weight of a new frame in each background pixel's mean and variance.
    pub learning_rate: f64,
    /// Foreground beyond this many standard deviations from the mean.
    pub threshold_sigmas: f64,
    /// The smallest standard deviation, in gray levels (sensor noise).
    pub min_sigma: f64,
    /// A pixel darker than the background by a ratio in
    /// [shadow_ratio, 1) is a shadow, not foreground; 1 turns this off.
    pub shadow_ratio: f64,
    /// Follow global illumination changes (the frame's gain against the
    /// model) at once instead of at `learning_rate`.
    pub illumination: bool,
    /// A frame with more foreground than this fraction is refused (the
    /// lights changed, the camera moved, the lens was covered) and the
    /// model starts learning again.
    pub max_foreground: f64,
}

impl Default for BackgroundParams {
    fn default() -> Self {
        BackgroundParams {
            bootstrap_frames: 30,
            learning_rate: 0.01,
            threshold_sigmas: 3.5,
            min_sigma: 4.0,
            shadow_ratio: 0.55,
            illumination: true,
            max_foreground: 0.9,
        }
    }
}

impl BackgroundParams {
    /// The first value out of its range: (field, why).
    pub fn check(&self) -> Result<(), (&'static str, String)> {
        if !(1..=255).contains(&self.bootstrap_frames) {
            return Err((
                "background.bootstrap_frames",
                format!("{} must be in [1, 255]", self.bootstrap_frames),
            ));
        }
        for (field, v, lo, hi, lo_open) in [
            (
                "background.learning_rate",
                self.learning_rate,
                0.0,
                1.0,
                true,
            ),
            (
                "background.threshold_sigmas",
                self.threshold_sigmas,
                0.5,
                50.0,
                false,
            ),
            ("background.min_sigma", self.min_sigma, 0.5, 128.0, false),
            (
                "background.shadow_ratio",
                self.shadow_ratio,
                0.0,
                1.0,
                false,
            ),
            (
                "background.max_foreground",
                self.max_foreground,
                0.0,
                1.0,
                true,
            ),
        ] {
            if !(v.is_finite() && v <= hi && (v > lo || (!lo_open && v == lo))) {
                let open = if lo_open { "(" } else { "[" };
                return Err((
                    field,
                    format!("{v} must be finite and in {open}{lo}, {hi}]"),
                ));
            }
        }
        Ok(())
    }
}

/// What became of one frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Classified {
    /// Learned for the bootstrap; `left` frames to go (0: the model is
    /// made, the next frame is classified).
    Learning { left: u32 },
    /// A mask was written: its foreground pixels and the frame's gain.
    Mask { foreground: usize, gain: f32 },
    /// More foreground than `max_foreground`: no mask; the model learns
    /// again from the next frame.
    Relearn { foreground: usize },
}

pub struct Background {
    params: BackgroundParams,
    width: usize,
    height: usize,
    mean: Vec<f32>,
    var: Vec<f32>,
    /// The bootstrap's frames, `bootstrap_frames × width × height`.
    window: Vec<u8>,
    learned: u32,
    /// Per-pixel median scratch.
    values: Vec<u8>,
    ratios: Box<[u32; RATIO_BINS]>,
    /// The variance's learning gate, (c², 1 / E[z² | |z| ≤ c]) for a
    /// standard normal z: see [`var_gate`].
    var_gate: (f32, f32),
}

/// The variance learns from pixels within this many σ of the mean (or
/// the foreground threshold, if lower). Learning from every pixel the
/// threshold lets through inflates it: a soft shadow's edge or a
/// subject's texture close to the background's, a little inside k·σ
/// for many frames, pulls the variance towards k²σ², which widens the
/// band, which lets more in. Measured on the stick figure over a
/// photograph (noise σ 8, 500 frames): misses 2.8 % of the figure in
/// the first 100 frames, 7.9 % after frame 300, the variance under the
/// figure's path 3.4× its bootstrap value; with the gate, 2.2 % and
/// 2.0 %, 1.3×.
const VAR_GATE_SIGMAS: f64 = 2.0;

/// (c², 1 / E[z² | |z| ≤ c]), z standard normal, c the gate in σ: the
/// variance of a normal truncated at ±c is σ²·(1 − 2cφ(c)/(2Φ(c) − 1)),
/// so a truncated sample's square, scaled by the second value, learns
/// σ² itself.
fn var_gate(threshold_sigmas: f64) -> (f32, f32) {
    let c = VAR_GATE_SIGMAS.min(threshold_sigmas);
    let pdf = (-0.5 * c * c).exp() / (2.0 * std::f64::consts::PI).sqrt();
    let mass = erf(c / std::f64::consts::SQRT_2);
    ((c * c) as f32, (1.0 / (1.0 - 2.0 * c * pdf / mass)) as f32)
}

/// The error function, |error| < 1.5e-7 (Abramowitz and Stegun 7.1.26).
fn erf(x: f64) -> f64 {
    let t = 1.0 / (1.0 + 0.327_591_1 * x.abs());
    let poly = t
        * (0.254_829_592
            + t * (-0.284_496_736
                + t * (1.421_413_741 + t * (-1.453_152_027 + t * 1.061_405_429))));
    (1.0 - poly * (-x * x).exp()).copysign(x)
}

/// Gain histogram: x/μ in [0.25, 4) on a log scale.
const RATIO_BINS: usize = 256;
const GAIN_GRID: usize = 8;

fn ratio_bin(r: f32) -> usize {
    // log2(r) in [-2, 2) → [0, 256).
    (((r.max(1e-6).log2() + 2.0) * 64.0) as isize).clamp(0, RATIO_BINS as isize - 1) as usize
}

fn bin_ratio(b: usize) -> f32 {
    ((b as f32 + 0.5) / 64.0 - 2.0).exp2()
}

impl Background {
    pub fn new(params: &BackgroundParams, width: usize, height: usize) -> Self {
        let n = width * height;
        // Filled with non-zero values, so that their pages are there now
        // (zeroed memory would come lazily, faulting on the hot path);
        // the bootstrap overwrites them.
        Background {
            params: params.clone(),
            width,
            height,
            mean: vec![1.0; n],
            var: vec![1.0; n],
            window: vec![1; params.bootstrap_frames as usize * n],
            learned: 0,
            values: vec![0; params.bootstrap_frames as usize * BLOCK],
            ratios: Box::new([0; RATIO_BINS]),
            var_gate: var_gate(params.threshold_sigmas),
        }
    }

    /// The model's size.
    pub fn size(&self) -> (usize, usize) {
        (self.width, self.height)
    }

    /// Whether the model is made (the bootstrap is over).
    pub fn ready(&self) -> bool {
        self.learned >= self.params.bootstrap_frames
    }

    /// Starts the bootstrap again.
    pub fn relearn(&mut self) {
        self.learned = 0;
    }

    /// The model's mean gray level of every pixel.
    pub fn mean(&self) -> &[f32] {
        &self.mean
    }

    /// Learns `gray` (rows `stride` apart) or, once the model is made,
    /// writes its silhouette into `mask` (packed, 1 = foreground) and
    /// learns its background pixels.
    pub fn segment(&mut self, gray: &[u8], stride: usize, mask: &mut [u8]) -> Classified {
        let (w, h) = (self.width, self.height);
        if !self.ready() {
            let frame = &mut self.window[self.learned as usize * w * h..][..w * h];
            for (row, f) in gray.chunks(stride).zip(frame.chunks_exact_mut(w)) {
                f.copy_from_slice(&row[..w]);
            }
            self.learned += 1;
            if self.ready() {
                self.bootstrap();
            }
            return Classified::Learning {
                left: self.params.bootstrap_frames - self.learned,
            };
        }
        let gain = if self.params.illumination {
            self.gain(gray, stride)
        } else {
            1.0
        };
        let p = &self.params;
        let k2 = (p.threshold_sigmas * p.threshold_sigmas) as f32;
        let min_var = (p.min_sigma * p.min_sigma) as f32;
        let shadow = p.shadow_ratio as f32;
        // Learned in the model's own scale: x / gain.
        let (a, inv_gain) = (p.learning_rate as f32, 1.0 / gain);
        let (gate2, unbias) = self.var_gate;
        let mut foreground = 0usize;
        for y in 0..h {
            let row = &gray[y * stride..][..w];
            let (mean, var) = (&mut self.mean[y * w..][..w], &mut self.var[y * w..][..w]);
            let m = &mut mask[y * w..][..w];
            // Branch-free, so that it runs 4 or 8 pixels at a time.
            let mut count = 0u32;
            for (((&g, mu), s2), m) in row.iter().zip(mean).zip(var).zip(m) {
                let v = g as f32 * inv_gain;
                let d = v - *mu;
                let outside = d * d > k2 * *s2;
                // Darker, by no more than the shadow ratio allows (give or
                // take the pixel's noise: e within k·σ).
                let e = shadow * *mu - v;
                let is_shadow = (d < 0.0) & ((e <= 0.0) | (e * e <= k2 * *s2));
                let fg = outside & !is_shadow;
                *m = fg as u8;
                count += fg as u32;
                // Learn background pixels only (not shadows); the
                // variance from those within the gate alone, unbiased.
                let l = if outside { 0.0 } else { a };
                *mu += l * d;
                // (The gate is within the threshold: outside, it is shut.)
                let lv = if d * d > gate2 * *s2 { 0.0 } else { a };
                let n = *s2 + lv * (unbias * d * d - *s2);
                *s2 = if n < min_var { min_var } else { n };
            }
            foreground += count as usize;
        }
        if foreground as f64 > p.max_foreground * (w * h) as f64 {
            self.relearn();
            return Classified::Relearn { foreground };
        }
        Classified::Mask { foreground, gain }
    }

    /// The frame's gain against the model: the median of x/μ over a
    /// sparse grid (foreground is a minority of pixels, so the median is
    /// the background's).
    fn gain(&mut self, gray: &[u8], stride: usize) -> f32 {
        let (w, h) = (self.width, self.height);
        self.ratios.fill(0);
        let mut n = 0u32;
        for y in (GAIN_GRID / 2..h).step_by(GAIN_GRID) {
            for x in (GAIN_GRID / 2..w).step_by(GAIN_GRID) {
                let mu = self.mean[y * w + x];
                if mu >= 8.0 {
                    self.ratios[ratio_bin(gray[y * stride + x] as f32 / mu)] += 1;
                    n += 1;
                }
            }
        }
        if n < 16 {
            return 1.0;
        }
        let mut seen = 0;
        for (b, &c) in self.ratios.iter().enumerate() {
            seen += c;
            if 2 * seen >= n {
                return bin_ratio(b);
            }
        }
        1.0
    }

    /// The model from the window: per-pixel median, and a variance from
    /// the median absolute deviation (robust to a subject passing by).
    fn bootstrap(&mut self) {
        let (n, k) = (
            self.width * self.height,
            self.params.bootstrap_frames as usize,
        );
        let min_var = (self.params.min_sigma * self.params.min_sigma) as f32;
        // Blocks of BLOCK pixels: each frame's part of a block is read
        // at once (one cache line), the values then sorted per pixel.
        for start in (0..n).step_by(BLOCK) {
            let len = BLOCK.min(n - start);
            for f in 0..k {
                let src = &self.window[f * n + start..][..len];
                for (i, &v) in src.iter().enumerate() {
                    self.values[i * k + f] = v;
                }
            }
            for i in 0..len {
                let vals = &mut self.values[i * k..][..k];
                let (_, &mut med, _) = vals.select_nth_unstable(k / 2);
                for v in vals.iter_mut() {
                    *v = v.abs_diff(med);
                }
                let (_, &mut mad, _) = vals.select_nth_unstable(k / 2);
                let sigma = 1.4826 * mad as f32;
                self.mean[start + i] = med as f32;
                self.var[start + i] = (sigma * sigma).max(min_var);
            }
        }
    }
}

/// Pixels per block of the bootstrap's median.
const BLOCK: usize = 64;

#[cfg(test)]
mod tests {
    use super::*;

    /// A textured background with noise, a bright square moving over it.
    fn scene(w: usize, h: usize, t: usize, square: Option<(usize, usize)>, gain: f32) -> Vec<u8> {
        let mut g = vec![0u8; w * h];
        let mut s = (t as u64 + 1).wrapping_mul(0x9e3779b97f4a7c15);
        for y in 0..h {
            for x in 0..w {
                s ^= s << 13;
                s ^= s >> 7;
                s ^= s << 17;
                let noise = (s % 7) as f32 - 3.0;
                let bg = 60.0 + ((x / 4 + y / 4) % 2) as f32 * 60.0 + noise;
                let mut v = bg * gain;
                if let Some((sx, sy)) = square
                    && (sx..sx + 10).contains(&x)
                    && (sy..sy + 10).contains(&y)
                {
                    v = 230.0;
                }
                g[y * w + x] = v.clamp(0.0, 255.0) as u8;
            }
        }
        g
    }

    fn params() -> BackgroundParams {
        BackgroundParams {
            bootstrap_frames: 9,
            ..BackgroundParams::default()
        }
    }

    #[test]
    fn a_moving_square_in_the_bootstrap_is_not_learned_and_is_found() {
        let (w, h) = (48, 32);
        let mut bg = Background::new(&params(), w, h);
        let mut mask = vec![0u8; w * h];
        for t in 0..9 {
            // The subject crosses the scene during the bootstrap.
            let sq = Some((t * 4, 10));
            let c = bg.segment(&scene(w, h, t, sq, 1.0), w, &mut mask);
            assert_eq!(c, Classified::Learning { left: 8 - t as u32 });
        }
        let c = bg.segment(&scene(w, h, 100, Some((20, 12)), 1.0), w, &mut mask);
        let Classified::Mask { foreground, .. } = c else {
            panic!("{c:?}")
        };
        let inside = (12..22)
            .flat_map(|y| (20..30).map(move |x| (x, y)))
            .filter(|&(x, y)| mask[y * w + x] == 1)
            .count();
        assert_eq!(inside, 100, "the square is foreground");
        assert!(
            foreground <= 100 + 5,
            "{foreground} px: noise is not foreground"
        );
    }

    #[test]
    fn a_still_subject_is_not_absorbed_and_illumination_is_followed() {
        let (w, h) = (48, 32);
        let mut bg = Background::new(&params(), w, h);
        let mut mask = vec![0u8; w * h];
        for t in 0..9 {
            bg.segment(&scene(w, h, t, None, 1.0), w, &mut mask);
        }
        // 300 frames of a still subject while the light dims by 20 %.
        for t in 0..300 {
            let gain = 1.0 - 0.2 * t as f32 / 300.0;
            let c = bg.segment(&scene(w, h, 10 + t, Some((5, 5)), gain), w, &mut mask);
            let Classified::Mask {
                foreground,
                gain: g,
            } = c
            else {
                panic!("{c:?}")
            };
            assert!((g - gain).abs() < 0.05, "frame {t}: gain {g} for {gain}");
            assert!((95..=110).contains(&foreground), "frame {t}: {foreground}");
        }
    }

    #[test]
    fn without_illumination_a_brighter_scene_is_foreground() {
        let (w, h) = (48, 32);
        let p = BackgroundParams {
            illumination: false,
            ..params()
        };
        let mut bg = Background::new(&p, w, h);
        let mut mask = vec![0u8; w * h];
        for t in 0..9 {
            bg.segment(&scene(w, h, t, None, 1.0), w, &mut mask);
        }
        let c = bg.segment(&scene(w, h, 50, None, 1.3), w, &mut mask);
        // All of the scene lit 30 % up: refused, and the model relearns.
        assert!(matches!(c, Classified::Relearn { .. }), "{c:?}");
        assert!(!bg.ready());
    }

    #[test]
    fn a_soft_shadow_is_background_and_a_dark_subject_is_not() {
        let (w, h) = (48, 32);
        let mut bg = Background::new(&params(), w, h);
        let mut mask = vec![0u8; w * h];
        for t in 0..9 {
            bg.segment(&scene(w, h, t, None, 1.0), w, &mut mask);
        }
        let mut g = scene(w, h, 20, None, 1.0);
        for y in 20..30 {
            for x in 0..20 {
                g[y * w + x] = (g[y * w + x] as f32 * 0.7) as u8; // a shadow
            }
            for x in 30..40 {
                g[y * w + x] = (g[y * w + x] as f32 * 0.2) as u8; // a dark subject
            }
        }
        let c = bg.segment(&g, w, &mut mask);
        assert!(matches!(c, Classified::Mask { .. }), "{c:?}");
        let count = |x0: usize, x1: usize| {
            (20..30)
                .flat_map(|y| (x0..x1).map(move |x| (x, y)))
                .filter(|&(x, y)| mask[y * w + x] == 1)
                .count()
        };
        assert!(count(0, 20) <= 4, "shadow: {}", count(0, 20));
        assert_eq!(count(30, 40), 100, "dark subject");
    }

    /// Gray frames of a flat scene at 120 with Gaussian noise of σ 10
    /// (xorshift, Box-Muller), a fraction `near` of them darkened by
    /// 2.7σ: inside the 3.5σ threshold, as a soft shadow's edge or a
    /// subject's texture close to the background's.
    fn noisy(
        w: usize,
        h: usize,
        frames: usize,
        near: f64,
        seed: u64,
    ) -> impl Iterator<Item = Vec<u8>> {
        let mut s = 0x2545_f491_4f6c_dd1d_u64 ^ seed;
        let mut uniform = move || {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            ((s >> 11) as f64 + 0.5) / (1u64 << 53) as f64
        };
        (0..frames).map(move |_| {
            let offset = if uniform() < near { -27.0 } else { 0.0 };
            (0..w * h)
                .map(|_| {
                    let z = (-2.0 * uniform().ln()).sqrt()
                        * (2.0 * std::f64::consts::PI * uniform()).cos();
                    (120.0 + offset + 10.0 * z).round() as u8
                })
                .collect()
        })
    }

    /// The model's σ² over `frames` frames (after its bootstrap), as a
    /// ratio to the noise's, averaged over the pixels.
    fn learned_variance(frames: usize, near: f64) -> f64 {
        let (w, h) = (16, 16);
        let p = BackgroundParams {
            bootstrap_frames: 9,
            learning_rate: 0.02,
            illumination: false,
            ..BackgroundParams::default()
        };
        let mut bg = Background::new(&p, w, h);
        let mut mask = vec![0u8; w * h];
        // A bootstrap of the noise alone; the near frames after it.
        for g in noisy(w, h, 9, 0.0, 1).chain(noisy(w, h, frames, near, 2)) {
            bg.segment(&g, w, &mut mask);
        }
        bg.var.iter().map(|&v| v as f64).sum::<f64>() / (w * h) as f64 / 100.0
    }

    /// Sensor noise alone: the variance learned is the noise's. Seen
    /// failing without the truncation's correction (0.52: a
    /// variance too small narrows its own gate).
    #[test]
    fn the_variance_learned_is_the_noise_s() {
        let r = learned_variance(1500, 0.0);
        assert!(
            (0.9..1.1).contains(&r),
            "σ² learned / σ² of the noise: {r:.3}"
        );
    }

    /// One frame in ten a little darker, inside the threshold: the
    /// variance does not grow towards it. Seen failing with every
    /// pixel inside the threshold learned, as before the gate (1.50).
    #[test]
    fn values_near_the_threshold_do_not_inflate_the_variance() {
        let r = learned_variance(1500, 0.1);
        assert!(r < 1.35, "σ² learned / σ² of the noise: {r:.3}");
    }

    #[test]
    fn validation_names_the_field() {
        let bad = |p: BackgroundParams| p.check().unwrap_err().0;
        let d = BackgroundParams::default;
        assert_eq!(
            bad(BackgroundParams {
                bootstrap_frames: 0,
                ..d()
            }),
            "background.bootstrap_frames"
        );
        assert_eq!(
            bad(BackgroundParams {
                learning_rate: 0.0,
                ..d()
            }),
            "background.learning_rate"
        );
        assert_eq!(
            bad(BackgroundParams {
                min_sigma: f64::NAN,
                ..d()
            }),
            "background.min_sigma"
        );
        assert_eq!(
            bad(BackgroundParams {
                shadow_ratio: 1.5,
                ..d()
            }),
            "background.shadow_ratio"
        );
        d().check().unwrap();
    }
}
