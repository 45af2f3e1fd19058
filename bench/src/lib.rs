//! Shared inputs for the benchmarks: a stick-figure silhouette, drawn as
//! capsules (the shape the synthetic source renders), at any resolution.

/// A capsule: the points within `r` of the segment from `a` to `b` (x, y).
#[derive(Clone, Copy, Debug)]
pub struct Capsule {
    pub a: [f64; 2],
    pub b: [f64; 2],
    pub r: f64,
}

/// Draws the capsules into a `width × height` mask (1 = foreground),
/// touching only each capsule's bounding box.
pub fn draw_capsules(width: usize, height: usize, capsules: &[Capsule], mask: &mut [u8]) {
    for c in capsules {
        let (x0, x1) = (c.a[0].min(c.b[0]) - c.r, c.a[0].max(c.b[0]) + c.r);
        let (y0, y1) = (c.a[1].min(c.b[1]) - c.r, c.a[1].max(c.b[1]) + c.r);
        let clamp = |v: f64, n: usize| (v.max(0.0) as usize).min(n);
        let (d, len2) = {
            let d = [c.b[0] - c.a[0], c.b[1] - c.a[1]];
            (d, d[0] * d[0] + d[1] * d[1])
        };
        for y in clamp(y0.floor(), height)..clamp(y1.ceil() + 1.0, height) {
            for x in clamp(x0.floor(), width)..clamp(x1.ceil() + 1.0, width) {
                let p = [x as f64 - c.a[0], y as f64 - c.a[1]];
                let t = if len2 > 0.0 {
                    ((p[0] * d[0] + p[1] * d[1]) / len2).clamp(0.0, 1.0)
                } else {
                    0.0
                };
                let (ex, ey) = (p[0] - t * d[0], p[1] - t * d[1]);
                if ex * ex + ey * ey <= c.r * c.r {
                    mask[y * width + x] = 1;
                }
            }
        }
    }
}

/// A person-like figure (torso, head, bent arms and legs) filling about
/// 80 % of the image height: a typical tracking silhouette, mostly
/// background, foreground about 10 % of the pixels.
pub fn stick_figure(width: usize, height: usize) -> Vec<u8> {
    let s = height as f64 / 480.0;
    let cx = width as f64 / 2.0;
    let p = |x: f64, y: f64| [cx + x * s, y * s];
    let limb = |a, b, r: f64| Capsule { a, b, r: r * s };
    let figure = [
        limb(p(0.0, 140.0), p(0.0, 270.0), 28.0),     // torso
        limb(p(0.0, 85.0), p(0.0, 95.0), 30.0),       // head
        limb(p(0.0, 140.0), p(-70.0, 190.0), 11.0),   // left upper arm
        limb(p(-70.0, 190.0), p(-110.0, 120.0), 9.0), // left forearm
        limb(p(0.0, 140.0), p(75.0, 175.0), 11.0),    // right upper arm
        limb(p(75.0, 175.0), p(140.0, 210.0), 9.0),   // right forearm
        limb(p(0.0, 270.0), p(-45.0, 350.0), 15.0),   // left thigh
        limb(p(-45.0, 350.0), p(-60.0, 440.0), 12.0), // left shin
        limb(p(0.0, 270.0), p(40.0, 355.0), 15.0),    // right thigh
        limb(p(40.0, 355.0), p(90.0, 430.0), 12.0),   // right shin
    ];
    let mut mask = vec![0u8; width * height];
    draw_capsules(width, height, &figure, &mut mask);
    mask
}

/// The resolutions every image benchmark runs at.
pub const RESOLUTIONS: [(usize, usize); 3] = [(640, 480), (1280, 720), (1920, 1080)];

#[cfg(test)]
mod tests {
    #[test]
    fn figure_is_mostly_background() {
        let m = super::stick_figure(640, 480);
        let fg = m.iter().filter(|&&p| p != 0).count() as f64 / m.len() as f64;
        assert!((0.03..0.2).contains(&fg), "{fg}");
    }
}
