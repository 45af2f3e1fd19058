//! Shapes for the tests.
#![allow(dead_code)]

use skelstream_distmap::{
    Mask, Method as DistMethod, Scratch as DistScratch, Spacing, distance_map,
};

pub struct Rng(pub u64);
impl Rng {
    pub fn next(&mut self) -> u64 {
        let mut x = self.0;
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        self.0 = x;
        x
    }
    pub fn below(&mut self, n: u64) -> u64 {
        self.next() % n.max(1)
    }
    pub fn f(&mut self) -> f64 {
        (self.next() >> 11) as f64 / (1u64 << 53) as f64
    }
}

pub fn capsule(px: &mut [u8], w: usize, h: usize, a: (f64, f64), b: (f64, f64), r: f64) {
    let (dx, dy) = (b.0 - a.0, b.1 - a.1);
    let len2 = dx * dx + dy * dy;
    for y in 0..h {
        for x in 0..w {
            let (px_, py) = (x as f64 - a.0, y as f64 - a.1);
            let t = if len2 > 0.0 {
                ((px_ * dx + py * dy) / len2).clamp(0.0, 1.0)
            } else {
                0.0
            };
            let (ex, ey) = (px_ - t * dx, py - t * dy);
            if ex * ex + ey * ey <= r * r {
                px[y * w + x] = 1;
            }
        }
    }
}

pub fn disc(px: &mut [u8], w: usize, h: usize, c: (f64, f64), r: f64, value: u8) {
    for y in 0..h {
        for x in 0..w {
            if (x as f64 - c.0).powi(2) + (y as f64 - c.1).powi(2) <= r * r {
                px[y * w + x] = value;
            }
        }
    }
}

/// A random shape: blobs (some with holes cut), lines, single pixels,
/// possibly over the border.
pub fn random_shape(rng: &mut Rng) -> (usize, usize, Vec<u8>) {
    let w = 1 + rng.below(60) as usize;
    let h = 1 + rng.below(60) as usize;
    let mut px = vec![0u8; w * h];
    match rng.below(6) {
        0 => px.fill(1),
        1 => {}
        _ => {
            for _ in 0..1 + rng.below(5) {
                let c = (rng.f() * w as f64, rng.f() * h as f64);
                match rng.below(4) {
                    0 => {
                        let b = (rng.f() * w as f64, rng.f() * h as f64);
                        capsule(&mut px, w, h, c, b, rng.f() * 6.0);
                    }
                    1 => {
                        let i = rng.below((w * h) as u64) as usize;
                        px[i] = 1;
                    }
                    _ => disc(&mut px, w, h, c, 1.0 + rng.f() * 15.0, 1),
                }
            }
            for _ in 0..rng.below(4) {
                let c = (rng.f() * w as f64, rng.f() * h as f64);
                disc(&mut px, w, h, c, rng.f() * 4.0, 0);
            }
        }
    }
    (w, h, px)
}

pub fn edt(px: &[u8], w: usize, h: usize) -> Vec<f32> {
    let mut d = vec![0f32; w * h];
    let m = Mask::packed(px, w, h).unwrap();
    distance_map(
        DistMethod::Edt,
        &m,
        Spacing::UNIT,
        &mut d,
        &mut DistScratch::new(),
    )
    .unwrap();
    d
}

/// A shape of one of five categories, at a random scale, place and
/// thickness: 0 ring, 1 T, 2 plus, 3 L, 4 bar.
pub fn category_shape(rng: &mut Rng, category: usize, w: usize, h: usize) -> Vec<u8> {
    let mut px = vec![0u8; w * h];
    let s = 0.6 + 0.4 * rng.f();
    let (cx, cy) = (
        w as f64 / 2.0 + (rng.f() - 0.5) * 10.0,
        h as f64 / 2.0 + (rng.f() - 0.5) * 10.0,
    );
    let (half, r) = (0.4 * s * w.min(h) as f64, 2.5 + 3.0 * rng.f());
    match category {
        0 => {
            disc(&mut px, w, h, (cx, cy), half, 1);
            disc(&mut px, w, h, (cx, cy), half - 2.0 * r, 0);
        }
        1 => {
            capsule(
                &mut px,
                w,
                h,
                (cx - half, cy - half),
                (cx + half, cy - half),
                r,
            );
            capsule(&mut px, w, h, (cx, cy - half), (cx, cy + half), r);
        }
        2 => {
            capsule(&mut px, w, h, (cx - half, cy), (cx + half, cy), r);
            capsule(&mut px, w, h, (cx, cy - half), (cx, cy + half), r);
        }
        3 => {
            capsule(
                &mut px,
                w,
                h,
                (cx - half, cy - half),
                (cx - half, cy + half),
                r,
            );
            capsule(
                &mut px,
                w,
                h,
                (cx - half, cy + half),
                (cx + half, cy + half),
                r,
            );
        }
        _ => capsule(
            &mut px,
            w,
            h,
            (cx - half, cy),
            (cx + half, cy + 0.3 * half * (rng.f() - 0.5)),
            r + 2.0,
        ),
    }
    px
}
