//! The synthetic figure as a camera sees it (`appearance = "gray"`): the
//! figure's silhouette, in striped cloth (light and dark diagonal stripes
//! 4 px across a row), over a background (a
//! texture drawn from the seed, or a photograph), a soft shadow cast
//! under it, a slow global illumination drift, and Gaussian sensor
//! noise. Deterministic per seed and frame. Every buffer is made by
//! [`Scene::new`]; [`Scene::draw`] allocates nothing.

/// How the scene looks.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Look {
    /// Gaussian noise of each pixel, in gray levels.
    pub noise_sigma: f64,
    /// Relative amplitude of the global illumination drift (a sine over
    /// [`DRIFT_PERIOD`] frames).
    pub illumination_drift: f64,
    /// Darkening at the shadow's centre (0: no shadow).
    pub shadow: f64,
    /// The shadow's offset from the figure and its blur, in limb radii.
    pub radius: f64,
}

/// Frames per period of the illumination drift.
pub const DRIFT_PERIOD: f64 = 900.0;
const NOISE_TABLE: usize = 1 << 16;

pub struct Scene {
    width: usize,
    height: usize,
    look: Look,
    seed: u64,
    backdrop: Vec<u8>,
    /// N(0, 1) samples.
    noise: Vec<f32>,
    /// The shadow: the figure shifted and box-blurred (row sums, then
    /// the blurred coverage, 0–1), and a row's prefix sums.
    sums: Vec<u32>,
    cover: Vec<f32>,
    column: Vec<u32>,
    prefix: Vec<u32>,
}

fn hash(mut x: u64) -> u64 {
    x ^= x >> 33;
    x = x.wrapping_mul(0xff51afd7ed558ccd);
    x ^= x >> 33;
    x = x.wrapping_mul(0xc4ceb9fe1a85ec53);
    x ^ (x >> 33)
}

/// The seed's background texture: soft blobs and a faint tiling, in the
/// dark-to-middle grays (the figure is lighter).
fn texture(width: usize, height: usize, seed: u64, out: &mut [u8]) {
    let ph = |i: u64| (hash(seed ^ i) >> 11) as f64 / (1u64 << 53) as f64 * std::f64::consts::TAU;
    let (a, b, c) = (ph(1), ph(2), ph(3));
    for y in 0..height {
        for x in 0..width {
            let (fx, fy) = (x as f64, y as f64);
            let blobs =
                (fx / 23.0 + a).sin() * (fy / 17.0 + b).sin() + 0.5 * ((fx + fy) / 41.0 + c).sin();
            let tile = ((x / 16 + y / 16) % 2) as f64;
            out[y * width + x] = (95.0 + 35.0 * blobs + 14.0 * tile).clamp(0.0, 255.0) as u8;
        }
    }
}

impl Scene {
    /// A scene of `width × height`; `backdrop`, when given, is a gray
    /// image of that size (see [`read_backdrop`]).
    pub fn new(
        width: usize,
        height: usize,
        look: Look,
        seed: u64,
        backdrop: Option<Vec<u8>>,
    ) -> Self {
        let backdrop = backdrop.unwrap_or_else(|| {
            let mut t = vec![0; width * height];
            texture(width, height, seed, &mut t);
            t
        });
        assert_eq!(backdrop.len(), width * height);
        // Box–Muller, once.
        // Longer by a row, so that any row's noise is one slice.
        let mut noise = Vec::with_capacity(NOISE_TABLE + width + 1);
        for i in 0..(NOISE_TABLE + width + 1) as u64 / 2 + 1 {
            let u =
                |k| ((hash(seed ^ 0x5eed ^ (2 * i + k)) >> 11) as f64 + 0.5) / (1u64 << 53) as f64;
            let (r, th) = ((-2.0 * u(0).ln()).sqrt(), std::f64::consts::TAU * u(1));
            noise.push((r * th.cos()) as f32);
            noise.push((r * th.sin()) as f32);
        }
        Scene {
            width,
            height,
            look,
            seed,
            backdrop,
            noise,
            sums: vec![1; width * height],
            cover: vec![1.0; width * height],
            column: vec![0; width],
            prefix: vec![0; width + 1],
        }
    }

    /// The frame size.
    pub fn size(&self) -> (usize, usize) {
        (self.width, self.height)
    }

    /// The global gain of frame `t`.
    pub fn gain(&self, t: usize) -> f64 {
        1.0 + self.look.illumination_drift * (std::f64::consts::TAU * t as f64 / DRIFT_PERIOD).sin()
    }

    /// Draws frame `t`: `figure` (packed mask, 1 = figure; `None`: the
    /// empty scene) as the camera sees it, into `gray` (packed).
    pub fn draw(&mut self, figure: Option<&[u8]>, t: usize, gray: &mut [u8]) {
        let (w, h) = (self.width, self.height);
        let look = self.look;
        let shading = figure.is_some() && look.shadow > 0.0;
        if shading {
            self.shadow(figure.unwrap());
        }
        let gain = self.gain(t) as f32;
        let sigma = look.noise_sigma as f32;
        let strength = if shading { look.shadow as f32 } else { 0.0 };
        const STRIPES: [f32; 2] = [215.0, 45.0];
        for y in 0..h {
            let off = hash(self.seed ^ ((t as u64) << 24) ^ y as u64) as usize % NOISE_TABLE;
            let row = y * w;
            let noise = &self.noise[off..][..w];
            let (back, cover) = (&self.backdrop[row..][..w], &self.cover[row..][..w]);
            let out = &mut gray[row..][..w];
            match figure {
                Some(f) => {
                    let f = &f[row..][..w];
                    for (x, ((((o, &b), &c), &n), &f)) in out
                        .iter_mut()
                        .zip(back)
                        .zip(cover)
                        .zip(noise)
                        .zip(f)
                        .enumerate()
                    {
                        // Cloth: fine diagonal stripes, dark and light, so
                        // that half of them stand out from any scene (a
                        // closing of radius 2 joins them).
                        let cloth = STRIPES[((x + y) / 4) & 1];
                        let scene = b as f32 * (1.0 - strength * c);
                        let v = if f != 0 { cloth } else { scene };
                        *o = (v * gain + sigma * n + 0.5).clamp(0.0, 255.0) as u8;
                    }
                }
                None => {
                    for ((o, &b), &n) in out.iter_mut().zip(back).zip(noise) {
                        *o = (b as f32 * gain + sigma * n + 0.5).clamp(0.0, 255.0) as u8;
                    }
                }
            }
        }
    }

    /// `cover`: the figure shifted down and right by 1.5 radii and
    /// box-blurred over 2 radii, 0–1.
    fn shadow(&mut self, figure: &[u8]) {
        let (w, h) = (self.width, self.height);
        let shift = (1.5 * self.look.radius).round() as usize;
        let r = (self.look.radius.round() as usize).max(1);
        self.cover.fill(0.0);
        // The rows holding the figure, and the rows its shadow reaches.
        let Some(top) = figure.chunks_exact(w).position(|row| row.contains(&1)) else {
            return;
        };
        let bottom = h - figure
            .chunks_exact(w)
            .rev()
            .position(|row| row.contains(&1))
            .unwrap();
        let (y0, y1) = (
            (top + shift).saturating_sub(r).min(h),
            (bottom + shift + r).min(h),
        );
        // Row sums of the shifted figure over [x-r, x+r], by prefix sums.
        for y in y0..y1 {
            let sums = &mut self.sums[y * w..][..w];
            let Some(sy) = y
                .checked_sub(shift)
                .filter(|&sy| (top..bottom).contains(&sy))
            else {
                sums.fill(0);
                continue;
            };
            let f = &figure[sy * w..][..w];
            // prefix[i] = figure pixels in [0, i - shift).
            let p = &mut self.prefix;
            p[0] = 0;
            for i in 0..w {
                p[i + 1] = p[i] + (i >= shift && f[i - shift] != 0) as u32;
            }
            for (x, s) in sums.iter_mut().enumerate() {
                *s = p[(x + r + 1).min(w)] - p[x.saturating_sub(r)];
            }
        }
        // Column sums of the row sums over [y-r, y+r], running, into
        // `cover` (`column` holds the running sums).
        let area = ((2 * r + 1) * (2 * r + 1)) as f32;
        let col = &mut self.column[..w];
        col.fill(0);
        for yy in y0..(y0 + r).min(y1) {
            col.iter_mut()
                .zip(&self.sums[yy * w..][..w])
                .for_each(|(c, &s)| *c += s);
        }
        for y in y0..y1 {
            if y + r < y1 {
                col.iter_mut()
                    .zip(&self.sums[(y + r) * w..][..w])
                    .for_each(|(c, &s)| *c += s);
            }
            if y > y0 + r {
                col.iter_mut()
                    .zip(&self.sums[(y - r - 1) * w..][..w])
                    .for_each(|(c, &s)| *c -= s);
            }
            for (o, &c) in self.cover[y * w..][..w].iter_mut().zip(col.iter()) {
                *o = c as f32 / area;
            }
        }
    }
}

/// Reads a background image at `width × height` (resized if needed), gray.
pub fn read_backdrop(path: &str, width: usize, height: usize) -> Result<Vec<u8>, String> {
    crate::images::read_gray(path, "backdrop", width, height, true)
}

impl Scene {
    /// The scene `params` describe (`[source]`'s gray appearance keys,
    /// its backdrop read and resized), at `width × height`.
    pub fn from_params(
        params: &crate::Params,
        width: usize,
        height: usize,
    ) -> Result<Self, String> {
        let backdrop = match params.backdrop.as_str() {
            "" => None,
            path => Some(read_backdrop(path, width, height)?),
        };
        let look = Look {
            noise_sigma: params.noise_sigma,
            illumination_drift: params.illumination_drift,
            shadow: params.shadow,
            radius: params.radius,
        };
        Ok(Scene::new(width, height, look, params.seed, backdrop))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn look() -> Look {
        Look {
            noise_sigma: 8.0,
            illumination_drift: 0.1,
            shadow: 0.35,
            radius: 4.0,
        }
    }

    #[test]
    fn noise_has_the_asked_sigma_and_frames_are_deterministic() {
        let (w, h) = (64, 48);
        let mut a = Scene::new(
            w,
            h,
            Look {
                illumination_drift: 0.0,
                ..look()
            },
            7,
            Some(vec![100; w * h]),
        );
        let (mut g1, mut g2) = (vec![0; w * h], vec![0; w * h]);
        a.draw(None, 3, &mut g1);
        let mean = g1.iter().map(|&v| v as f64).sum::<f64>() / (w * h) as f64;
        let var = g1.iter().map(|&v| (v as f64 - mean).powi(2)).sum::<f64>() / (w * h) as f64;
        assert!((mean - 100.0).abs() < 0.5, "{mean}");
        assert!((var.sqrt() - 8.0).abs() < 0.5, "sigma {}", var.sqrt());
        let mut b = Scene::new(
            w,
            h,
            Look {
                illumination_drift: 0.0,
                ..look()
            },
            7,
            Some(vec![100; w * h]),
        );
        b.draw(None, 3, &mut g2);
        assert_eq!(g1, g2);
        b.draw(None, 4, &mut g2);
        assert_ne!(g1, g2, "noise changes from frame to frame");
    }

    #[test]
    fn the_figure_is_lighter_and_its_shadow_darkens_the_scene_below_it() {
        let (w, h) = (64, 48);
        let quiet = Look {
            noise_sigma: 0.0,
            illumination_drift: 0.0,
            ..look()
        };
        let mut s = Scene::new(w, h, quiet, 7, Some(vec![100; w * h]));
        let mut fig = vec![0u8; w * h];
        for y in 10..20 {
            for x in 10..20 {
                fig[y * w + x] = 1;
            }
        }
        let mut g = vec![0; w * h];
        s.draw(Some(&fig), 0, &mut g);
        // The cloth's stripes, light and dark.
        let stripes = [
            g[15 * w + 15],
            g[15 * w + 16],
            g[15 * w + 17],
            g[15 * w + 18],
        ];
        assert!(
            stripes.iter().any(|&v| v >= 200) && stripes.iter().any(|&v| v <= 60),
            "{stripes:?}"
        );
        // Below and right of the figure (shift 6): the shadow, at most 35 % darker.
        let under = g[24 * w + 24];
        assert!((65..95).contains(&under), "shadow {under}");
        assert_eq!(g[40 * w + 5], 100, "far away: untouched");
        // The drift scales everything.
        let mut d = Scene::new(
            w,
            h,
            Look {
                noise_sigma: 0.0,
                ..look()
            },
            7,
            Some(vec![100; w * h]),
        );
        let quarter = (DRIFT_PERIOD / 4.0) as usize;
        d.draw(None, quarter, &mut g);
        assert_eq!(g[0], 110);
    }
}
