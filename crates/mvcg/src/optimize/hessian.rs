//! The block-sparse Gauss-Newton Hessian of a step: one `bsz x bsz` block per view (its own parameters) and one
//! per pair of neighbouring views (a view couples only with its neighbours), so that memory and assembly grow
//! linearly with the number of views.

/// The symmetric Hessian over `v` views of `bsz` parameters each, stored by blocks: the diagonal blocks in full,
/// the off-diagonal blocks of the upper triangle (block row `i` < block column `j`) only.
pub(super) struct BlockHessian {
    v: usize,
    bsz: usize,
    /// Per block row `i`: the block columns `j >= i` of its stored blocks, ascending (`i` itself first).
    cols: Vec<Vec<usize>>,
    /// Per block row `i`: the offset into `data` of each block of `cols[i]`.
    off: Vec<Vec<usize>>,
    /// The blocks, each row-major `bsz x bsz`.
    data: Vec<f64>,
}

impl BlockHessian {
    /// A zero Hessian with the pattern of the neighbour lists `nbrs` (view `i` couples with every `j` in
    /// `nbrs[i]`, and `j` with `i`).
    pub(super) fn new(bsz: usize, nbrs: &[Vec<usize>]) -> Self {
        let v = nbrs.len();
        let mut cols: Vec<Vec<usize>> = (0..v).map(|i| vec![i]).collect();
        for (i, n) in nbrs.iter().enumerate() {
            for &j in n {
                if j != i {
                    cols[i.min(j)].push(i.max(j));
                }
            }
        }
        let mut off = Vec::with_capacity(v);
        let mut next = 0usize;
        for c in cols.iter_mut() {
            c.sort_unstable();
            c.dedup();
            off.push((0..c.len()).map(|k| next + k * bsz * bsz).collect::<Vec<_>>());
            next += c.len() * bsz * bsz;
        }
        Self { v, bsz, cols, off, data: vec![0.0; next] }
    }

    /// Number of parameters (`v * bsz`).
    pub(super) fn dim(&self) -> usize {
        self.v * self.bsz
    }

    /// Parameters per view.
    pub(super) fn bsz(&self) -> usize {
        self.bsz
    }

    /// The block columns of block row `i` (`j >= i`, ascending, `i` first).
    pub(super) fn block_cols(&self, i: usize) -> &[usize] {
        &self.cols[i]
    }

    /// The offset into the storage of block `(i, j)`, `i <= j`, when it is in the pattern.
    fn block_offset(&self, i: usize, j: usize) -> Option<usize> {
        debug_assert!(i <= j);
        self.cols[i].binary_search(&j).ok().map(|k| self.off[i][k])
    }

    /// The storage index of entry `(r, c)` in the stored triangle (`None` outside the pattern or in the lower
    /// triangle of the off-diagonal blocks, which is not stored).
    pub(super) fn storage_index(&self, r: usize, c: usize) -> Option<usize> {
        let (bi, bj, li, lj) = (r / self.bsz, c / self.bsz, r % self.bsz, c % self.bsz);
        if bi > bj {
            return None;
        }
        self.block_offset(bi, bj).map(|o| o + li * self.bsz + lj)
    }

    /// The stored values (see [`BlockHessian::storage_index`]).
    pub(super) fn values(&self) -> &[f64] {
        &self.data
    }

    /// Entry `(r, c)` of the symmetric matrix (0 outside the pattern).
    #[cfg(test)]
    pub(super) fn get(&self, r: usize, c: usize) -> f64 {
        let (r, c) = if r / self.bsz <= c / self.bsz { (r, c) } else { (c, r) };
        self.storage_index(r, c).map_or(0.0, |k| self.data[k])
    }

    /// The diagonal entry `k`.
    pub(super) fn diag(&self, k: usize) -> f64 {
        let (b, l) = (k / self.bsz, k % self.bsz);
        self.data[self.off[b][0] + l * self.bsz + l]
    }

    /// Adds `val` to the diagonal block of view `i` at local `(r, c)`.
    #[inline]
    pub(super) fn add_diag(&mut self, i: usize, r: usize, c: usize, val: f64) {
        let o = self.off[i][0];
        self.data[o + r * self.bsz + c] += val;
    }

    /// Adds `scale` times the `2 bsz x 2 bsz` row-major block `e` of the edge `(i, j)` (parameters of `i` first,
    /// then of `j`): its diagonal parts to the views' blocks, its coupling part to the block of the pair.
    pub(super) fn add_edge(&mut self, i: usize, j: usize, e: &[f64], scale: f64) {
        let (b, e2) = (self.bsz, 2 * self.bsz);
        let (oi, oj) = (self.off[i][0], self.off[j][0]);
        for r in 0..b {
            for c in 0..b {
                self.data[oi + r * b + c] += scale * e[r * e2 + c];
                self.data[oj + r * b + c] += scale * e[(b + r) * e2 + b + c];
            }
        }
        let o = self.block_offset(i.min(j), i.max(j)).expect("an edge of the neighbour graph is in the pattern");
        for r in 0..b {
            for c in 0..b {
                // block (i, j) is rows of i, columns of j: stored as is when i < j, else transposed
                let val = scale * e[r * e2 + b + c];
                if i < j {
                    self.data[o + r * b + c] += val;
                } else {
                    self.data[o + c * b + r] += val;
                }
            }
        }
    }

    /// The dense matrix (tests).
    #[cfg(test)]
    pub(super) fn to_dense(&self) -> nalgebra::DMatrix<f64> {
        let p = self.dim();
        nalgebra::DMatrix::from_fn(p, p, |r, c| self.get(r, c))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn edges_assemble_to_the_dense_sum() {
        let bsz = 3;
        let nbrs = vec![vec![1, 3], vec![0], vec![3], vec![2, 0]];
        let mut h = BlockHessian::new(bsz, &nbrs);
        let mut dense = nalgebra::DMatrix::<f64>::zeros(12, 12);
        let e2 = 2 * bsz;
        for (i, n) in nbrs.iter().enumerate() {
            for &j in n {
                // a symmetric edge block J^T J of a random-ish row
                let row: Vec<f64> = (0..e2).map(|k| ((i * 7 + j * 3 + k) as f64 * 0.37).sin()).collect();
                let e: Vec<f64> = (0..e2 * e2).map(|k| row[k / e2] * row[k % e2]).collect();
                h.add_edge(i, j, &e, 0.5);
                let map = |k: usize| if k < bsz { i * bsz + k } else { j * bsz + k - bsz };
                for r in 0..e2 {
                    for c in 0..e2 {
                        dense[(map(r), map(c))] += 0.5 * e[r * e2 + c];
                    }
                }
            }
        }
        h.add_diag(2, 1, 1, 4.0);
        dense[(7, 7)] += 4.0;
        assert_eq!(h.to_dense(), dense);
        assert_eq!(h.diag(7), dense[(7, 7)]);
        // views 1 and 2 are not neighbours: their coupling is not stored
        assert_eq!(h.storage_index(3, 6), None);
        assert_eq!(h.block_cols(0), &[0, 1, 3]);
    }
}
