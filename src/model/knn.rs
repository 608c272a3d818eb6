//! The static kNN graph of DGCNN, computed on the host without gradient by partial selection
//! (O(N²) distances, O(N) selection per row instead of a full sort).

use super::layers::{index_tensor, to_host_ref};
use burn::prelude::*;

/// For each point of each batch item, the flat indices (`b·N + j`) of its `k` nearest points in
/// the same item, self included. `points`: `[B, N, C]` (any C); returns `[B·N·k]`.
///
/// The order within one point's `k` neighbours is unspecified (the network takes a max over
/// them).
pub fn knn_indices(points: &[f32], batch: usize, n: usize, c: usize, k: usize) -> Vec<usize> {
    let k = k.min(n);
    let mut out = Vec::with_capacity(batch * n * k);
    let mut d = vec![0.0f32; n];
    let mut order: Vec<usize> = Vec::with_capacity(n);
    for b in 0..batch {
        let item = &points[b * n * c..(b + 1) * n * c];
        for i in 0..n {
            let pi = &item[i * c..(i + 1) * c];
            for (j, dj) in d.iter_mut().enumerate() {
                let pj = &item[j * c..(j + 1) * c];
                let mut s = 0.0f32;
                for (a, q) in pi.iter().zip(pj) {
                    let t = a - q;
                    s += t * t;
                }
                *dj = s;
            }
            // Self first: its distance is 0, but duplicates tie with it.
            d[i] = f32::NEG_INFINITY;
            order.clear();
            order.extend(0..n);
            if k < n {
                order.select_nth_unstable_by(k - 1, |&x, &y| d[x].total_cmp(&d[y]));
            }
            out.extend(order[..k].iter().map(|&j| b * n + j));
        }
    }
    out
}

/// [`knn_indices`] of a tensor `[B, N, C]` as an index tensor `[B·N·k]` on its device.
pub fn knn_graph(points: &Tensor<3>, k: usize) -> Tensor<1, Int> {
    let [b, n, c] = points.dims();
    let host = to_host_ref(points);
    index_tensor(&knn_indices(&host, b, n, c, k), &points.device())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn neighbours_are_the_nearest_and_include_self() {
        // Points on a line at 0, 1, 3, 7 (two batch items, the second shifted by 100).
        let xs = [0.0, 1.0, 3.0, 7.0];
        let mut pts = Vec::new();
        for b in 0..2 {
            for x in xs {
                pts.extend([x + 100.0 * b as f32, 0.0, 0.0]);
            }
        }
        let idx = knn_indices(&pts, 2, 4, 3, 2);
        let mut p2: Vec<usize> = idx[4..6].to_vec();
        p2.sort();
        assert_eq!(p2, vec![1, 2]); // point 2 (x=3): itself and x=1
        let mut p7: Vec<usize> = idx[14..16].to_vec();
        p7.sort();
        assert_eq!(p7, vec![6, 7]); // second item, x=107: itself and x=103
    }
}
