//! Optimal assignment (Hungarian algorithm, Kuhn–Munkres with potentials,
//! O(n²m)) on a rectangular cost matrix, with buffers reused.

/// Rows assigned to distinct columns at minimum total cost; needs
/// `rows <= cols`. `cost` is row-major `rows × cols`; `out[r]` receives the
/// column of row r.
#[derive(Default, Debug)]
pub struct Hungarian {
    u: Vec<f64>,
    v: Vec<f64>,
    p: Vec<usize>,
    way: Vec<usize>,
    minv: Vec<f64>,
    used: Vec<bool>,
}

impl Hungarian {
    pub fn solve(&mut self, cost: &[f64], rows: usize, cols: usize, out: &mut Vec<usize>) {
        assert!(rows <= cols && cost.len() == rows * cols);
        let (n, m) = (rows, cols);
        for b in [&mut self.u, &mut self.minv] {
            b.clear();
        }
        self.u.resize(n + 1, 0.0);
        self.v.clear();
        self.v.resize(m + 1, 0.0);
        self.p.clear();
        self.p.resize(m + 1, 0);
        self.way.clear();
        self.way.resize(m + 1, 0);
        for i in 1..=n {
            self.p[0] = i;
            let mut j0 = 0;
            self.minv.clear();
            self.minv.resize(m + 1, f64::INFINITY);
            self.used.clear();
            self.used.resize(m + 1, false);
            loop {
                self.used[j0] = true;
                let i0 = self.p[j0];
                let (mut delta, mut j1) = (f64::INFINITY, 0);
                for j in 1..=m {
                    if self.used[j] {
                        continue;
                    }
                    let cur = cost[(i0 - 1) * m + (j - 1)] - self.u[i0] - self.v[j];
                    if cur < self.minv[j] {
                        self.minv[j] = cur;
                        self.way[j] = j0;
                    }
                    if self.minv[j] < delta {
                        delta = self.minv[j];
                        j1 = j;
                    }
                }
                for j in 0..=m {
                    if self.used[j] {
                        self.u[self.p[j]] += delta;
                        self.v[j] -= delta;
                    } else {
                        self.minv[j] -= delta;
                    }
                }
                j0 = j1;
                if self.p[j0] == 0 {
                    break;
                }
            }
            loop {
                let j1 = self.way[j0];
                self.p[j0] = self.p[j1];
                j0 = j1;
                if j0 == 0 {
                    break;
                }
            }
        }
        out.clear();
        out.resize(n, usize::MAX);
        for j in 1..=m {
            if self.p[j] != 0 {
                out[self.p[j] - 1] = j - 1;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_brute_force_on_small_matrices() {
        let mut h = Hungarian::default();
        let mut out = Vec::new();
        let mut seed = 3u64;
        for _ in 0..300 {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            let n = 1 + (seed >> 60) as usize % 4;
            let m = n + (seed >> 56) as usize % 3;
            let cost: Vec<f64> = (0..n * m)
                .map(|k| ((seed.rotate_left(k as u32 * 7) >> 40) % 100) as f64)
                .collect();
            h.solve(&cost, n, m, &mut out);
            let got: f64 = (0..n).map(|r| cost[r * m + out[r]]).sum();
            // Brute force over injections.
            fn best(cost: &[f64], n: usize, m: usize, r: usize, used: &mut Vec<bool>) -> f64 {
                if r == n {
                    return 0.0;
                }
                let mut b = f64::INFINITY;
                for c in 0..m {
                    if !used[c] {
                        used[c] = true;
                        b = b.min(cost[r * m + c] + best(cost, n, m, r + 1, used));
                        used[c] = false;
                    }
                }
                b
            }
            assert_eq!(got, best(&cost, n, m, 0, &mut vec![false; m]));
            let mut cols = out.clone();
            cols.sort();
            cols.dedup();
            assert_eq!(cols.len(), n);
        }
    }
}
