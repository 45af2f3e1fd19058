//! Reeb-graph descriptors tell apart shapes of different structure.

use crate::common::{Rng, category_shape};
use skelstream_skeleton::classify::{NearestNeighbour, describe, distance};

#[test]
fn nearest_neighbour_separates_five_categories() {
    let (w, h) = (80, 80);
    let mut rng = Rng(0xc1a55);
    let mut nn = NearestNeighbour::new();
    for c in 0..5 {
        for _ in 0..6 {
            nn.add(
                c,
                describe(&category_shape(&mut rng, c, w, h), w, h).unwrap(),
            );
        }
    }
    let (mut right, mut total) = (0, 0);
    let mut confusion = [[0usize; 5]; 5];
    for (c, row) in confusion.iter_mut().enumerate() {
        for _ in 0..10 {
            let d = describe(&category_shape(&mut rng, c, w, h), w, h).unwrap();
            let (label, _) = nn.classify(&d).unwrap();
            row[label] += 1;
            right += (label == c) as usize;
            total += 1;
        }
    }
    println!("confusion {confusion:?}");
    assert!(
        right as f64 >= 0.9 * total as f64,
        "{right}/{total}: {confusion:?}"
    );
}

#[test]
fn distance_is_a_metric_on_samples() {
    let (w, h) = (60, 60);
    let mut rng = Rng(7);
    let ds: Vec<_> = (0..12)
        .map(|i| describe(&category_shape(&mut rng, i % 5, w, h), w, h).unwrap())
        .collect();
    for a in &ds {
        assert_eq!(distance(a, a), 0.0);
        for b in &ds {
            assert_eq!(distance(a, b), distance(b, a));
            for c in &ds {
                assert!(distance(a, c) <= distance(a, b) + distance(b, c) + 1e-9);
            }
        }
    }
}
