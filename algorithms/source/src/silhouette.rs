//! Gray frames to binary silhouettes: a fixed threshold or Otsu's, with
//! inversion for dark figures on a light background.

/// Otsu's threshold of a 256-bin histogram: the level t that maximises the
/// between-class variance of {v <= t} and {v > t}. A flat histogram (one
/// gray level) gives that level.
pub fn otsu(hist: &[u64; 256]) -> u8 {
    let total: u64 = hist.iter().sum();
    if total == 0 {
        return 0;
    }
    let sum: f64 = hist
        .iter()
        .enumerate()
        .map(|(i, &c)| i as f64 * c as f64)
        .sum();
    let (mut w0, mut sum0, mut best, mut best_t) = (0u64, 0.0f64, -1.0f64, 0u8);
    for (t, &count) in hist.iter().enumerate() {
        w0 += count;
        sum0 += t as f64 * count as f64;
        let w1 = total - w0;
        if w0 == 0 {
            continue;
        }
        if w1 == 0 {
            break;
        }
        let (m0, m1) = (sum0 / w0 as f64, (sum - sum0) / w1 as f64);
        let between = w0 as f64 * w1 as f64 * (m0 - m1) * (m0 - m1);
        if between > best {
            best = between;
            best_t = t as u8;
        }
    }
    if best < 0.0 {
        // A single gray level.
        return hist.iter().position(|&c| c > 0).unwrap_or(0) as u8;
    }
    best_t
}

/// The histogram of a `width × height` gray image with rows `stride` apart.
pub fn histogram(gray: &[u8], width: usize, height: usize, stride: usize) -> [u64; 256] {
    let mut h = [0u64; 256];
    for row in gray.chunks(stride).take(height) {
        for &v in &row[..width] {
            h[v as usize] += 1;
        }
    }
    h
}

/// Writes the silhouette of `gray` into `out` (packed, `width × height`):
/// 1 where the level is above `threshold` (at or below with `invert`), else 0.
pub fn binarize(
    gray: &[u8],
    width: usize,
    height: usize,
    stride: usize,
    threshold: u8,
    invert: bool,
    out: &mut [u8],
) {
    for (row, o) in gray.chunks(stride).take(height).zip(out.chunks_mut(width)) {
        for (&v, o) in row[..width].iter().zip(o) {
            *o = ((v > threshold) != invert) as u8;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn otsu_splits_two_levels() {
        let mut h = [0u64; 256];
        h[40] = 700;
        h[200] = 300;
        let t = otsu(&h);
        assert!((40..200).contains(&t), "{t}");
        h = [0; 256];
        h[77] = 10;
        assert_eq!(otsu(&h), 77);
        assert_eq!(otsu(&[0; 256]), 0);
    }

    #[test]
    fn otsu_on_noisy_bimodal_image_separates_the_modes() {
        // Two modes around 60 and 180 with a spread of ±20.
        let mut h = [0u64; 256];
        for d in 0..=40u64 {
            h[40 + d as usize] += 100 - d.abs_diff(20) * 4;
            h[160 + d as usize] += 50 - d.abs_diff(20) * 2;
        }
        let t = otsu(&h);
        assert!((80..160).contains(&t), "{t}");
    }

    #[test]
    fn binarize_with_stride_and_inversion() {
        let gray = [10, 200, 99, 100, 250, 0, 0, 0];
        let mut out = [9u8; 4];
        binarize(&gray, 2, 2, 4, 100, false, &mut out);
        assert_eq!(out, [0, 1, 1, 0]);
        binarize(&gray, 2, 2, 4, 100, true, &mut out);
        assert_eq!(out, [1, 0, 0, 1]);
    }
}
