//! Drawing for the overlays: the input dimmed, lines and node markers.

use image::{GrayImage, Rgb, RgbImage};

/// The gray input at half brightness, as RGB.
pub fn dimmed(gray: &GrayImage) -> RgbImage {
    RgbImage::from_fn(gray.width(), gray.height(), |x, y| {
        let v = gray.get_pixel(x, y)[0] / 2;
        Rgb([v, v, v])
    })
}

fn put(img: &mut RgbImage, x: f64, y: f64, c: Rgb<u8>) {
    let (x, y) = (x.round() as i64, y.round() as i64);
    if x >= 0 && y >= 0 && (x as u32) < img.width() && (y as u32) < img.height() {
        img.put_pixel(x as u32, y as u32, c);
    }
}

/// A line from (x0, y0) to (x1, y1), one dot per pixel step.
pub fn line(img: &mut RgbImage, (x0, y0): (f64, f64), (x1, y1): (f64, f64), c: Rgb<u8>) {
    let steps = (x1 - x0).abs().max((y1 - y0).abs()).ceil().max(1.0) as usize;
    for s in 0..=steps {
        let t = s as f64 / steps as f64;
        put(img, x0 + t * (x1 - x0), y0 + t * (y1 - y0), c);
    }
}

/// A filled disc of radius about 2 at (x, y).
pub fn marker(img: &mut RgbImage, (x, y): (f64, f64), c: Rgb<u8>) {
    for dy in -2i64..=2 {
        for dx in -2i64..=2 {
            if dx * dx + dy * dy <= 5 {
                put(img, x.round() + dx as f64, y.round() + dy as f64, c);
            }
        }
    }
}
