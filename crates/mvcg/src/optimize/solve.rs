//! The damped solve of a step's normal equations over the active parameters: a sparse Cholesky factorisation
//! (`faer`, fill-reducing ordering) of the block-sparse Hessian. The symbolic factorisation depends only on the
//! pattern (the neighbour graph) and on the active parameters, so it is computed once and reused by every step
//! whose active set is unchanged.

use super::hessian::BlockHessian;
use faer::Side;
use faer::linalg::solvers::Solve;
use faer::sparse::linalg::solvers::{Llt, SymbolicLlt};
use faer::sparse::{SparseColMatRef, SymbolicSparseColMat};
use nalgebra::DVector;

/// The lower triangle of the Hessian restricted to an active set, in compressed columns, and its symbolic
/// Cholesky factorisation.
struct Pattern {
    active: Vec<usize>,
    csc: SymbolicSparseColMat<usize>,
    /// Per stored entry of `csc`: its index in the Hessian's storage.
    src: Vec<usize>,
    /// Per active column: the position of its diagonal entry in `csc`'s values.
    diag: Vec<usize>,
    symbolic: SymbolicLlt<usize>,
}

/// The sparse damped solver of a run (its cache of the symbolic factorisation).
#[derive(Default)]
pub(super) struct SparseSolver {
    pattern: Option<Pattern>,
    /// Symbolic factorisations computed (for the log and the tests).
    pub(super) symbolic_count: usize,
}

impl SparseSolver {
    /// Solves `(H_aa + lambda diag(H_aa)) d = -g_a` over the active indices (ascending), where `H = h + c u u^T`
    /// with the rank-one term `rank1 = (c, indices where u is 1)` (the scale gauge): the sparse part is factorised
    /// (its diagonal damped with the rank-one term's diagonal too, as a dense `H` would be) and the rank-one term is
    /// applied by Sherman-Morrison, `x = y - z (c u.y) / (1 + c u.z)` with `y = S^-1 b`, `z = S^-1 u`. `None` when the
    /// damped matrix is not positive definite or the solution is not finite.
    pub(super) fn solve_damped(
        &mut self,
        h: &BlockHessian,
        g: &DVector<f64>,
        active: &[usize],
        lambda: f64,
        rank1: Option<&(f64, Vec<usize>)>,
    ) -> Option<DVector<f64>> {
        let n = active.len();
        if n == 0 {
            return Some(DVector::zeros(0));
        }
        if self.pattern.as_ref().is_none_or(|p| p.active != active) {
            self.pattern = Some(build_pattern(h, active)?);
            self.symbolic_count += 1;
        }
        let p = self.pattern.as_ref().expect("built above");
        let hv = h.values();
        let mut val: Vec<f64> = p.src.iter().map(|&k| hv[k]).collect();
        // the rank-one term over the active indices: u as positions in `active`
        let (c, u): (f64, Vec<usize>) = match rank1 {
            Some((c, idx)) if *c > 0.0 => (*c, idx.iter().filter_map(|i| active.binary_search(i).ok()).collect()),
            _ => (0.0, vec![]),
        };
        let mut in_u = vec![false; n];
        for &k in &u {
            in_u[k] = true;
        }
        for (col, &d) in p.diag.iter().enumerate() {
            let rank1_diag = if in_u[col] { c } else { 0.0 };
            val[d] += lambda * (val[d] + rank1_diag) + 1e-12;
        }
        let mat = SparseColMatRef::new(p.csc.as_ref(), &val);
        let llt = Llt::try_new_with_symbolic(p.symbolic.clone(), mat, Side::Lower).ok()?;
        let mut b = faer::Col::<f64>::from_fn(n, |k| -g[active[k]]);
        llt.solve_in_place(b.as_mat_mut());
        if !u.is_empty() {
            let mut z = faer::Col::<f64>::from_fn(n, |k| if in_u[k] { 1.0 } else { 0.0 });
            llt.solve_in_place(z.as_mat_mut());
            let (uy, uz): (f64, f64) = (u.iter().map(|&k| b[k]).sum(), u.iter().map(|&k| z[k]).sum());
            let f = c * uy / (1.0 + c * uz);
            for k in 0..n {
                b[k] -= f * z[k];
            }
        }
        let x = DVector::from_fn(n, |k, _| b[k]);
        x.iter().all(|v| v.is_finite()).then_some(x)
    }
}

/// The lower-triangle pattern of `h` over `active` (ascending global indices) and its symbolic factorisation.
fn build_pattern(h: &BlockHessian, active: &[usize]) -> Option<Pattern> {
    let (dim, bsz) = (h.dim(), h.bsz());
    let mut pos = vec![usize::MAX; dim];
    for (k, &a) in active.iter().enumerate() {
        pos[a] = k;
    }
    let v = dim / bsz;
    // the active local indices of each view
    let per_view: Vec<Vec<usize>> =
        (0..v).map(|b| (b * bsz..(b + 1) * bsz).filter(|&k| pos[k] != usize::MAX).collect()).collect();
    // the lower triangle, column c: rows r >= c of the same view, then of the views coupled to it with a higher
    // index (the stored upper block (bc, bj) holds H[c][r] = H[r][c]), in ascending order
    let mut col_ptr = Vec::with_capacity(active.len() + 1);
    let (mut row_idx, mut src, mut diag) = (vec![], vec![], Vec::with_capacity(active.len()));
    col_ptr.push(0usize);
    for &c in active {
        let bc = c / bsz;
        for &r in per_view[bc].iter().filter(|&&r| r >= c) {
            if r == c {
                diag.push(row_idx.len());
            }
            row_idx.push(pos[r]);
            src.push(h.storage_index(c, r).expect("a view's own block is stored"));
        }
        for &bj in &h.block_cols(bc)[1..] {
            for &r in &per_view[bj] {
                row_idx.push(pos[r]);
                src.push(h.storage_index(c, r).expect("a coupled pair's block is stored"));
            }
        }
        col_ptr.push(row_idx.len());
    }
    let n = active.len();
    let csc = SymbolicSparseColMat::new_checked(n, n, col_ptr, None, row_idx);
    let symbolic = SymbolicLlt::try_new(csc.as_ref(), Side::Lower).ok()?;
    Some(Pattern { active: active.to_vec(), csc, src, diag, symbolic })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The sparse damped solve (with the rank-one term by Sherman-Morrison) equals the dense Cholesky solve of the same
    /// damped system.
    #[test]
    fn sparse_solve_matches_dense() {
        let bsz = 4;
        let nbrs = vec![vec![1, 4], vec![2], vec![3, 0], vec![4], vec![0, 1]];
        let mut h = BlockHessian::new(bsz, &nbrs);
        let e2 = 2 * bsz;
        for (i, n) in nbrs.iter().enumerate() {
            for &j in n {
                for t in 0..3 {
                    let row: Vec<f64> = (0..e2).map(|k| ((i * 11 + j * 5 + k * 3 + t) as f64 * 0.71).sin()).collect();
                    let e: Vec<f64> = (0..e2 * e2).map(|k| row[k / e2] * row[k % e2]).collect();
                    h.add_edge(i, j, &e, 1.0);
                }
            }
        }
        for k in 0..h.dim() {
            h.add_diag(k / bsz, k % bsz, k % bsz, 0.1);
        }
        let g = DVector::from_fn(h.dim(), |k, _| (k as f64 * 0.3).cos());
        // view 2 fixed, one more parameter inactive
        let active: Vec<usize> = (0..h.dim()).filter(|&k| k / bsz != 2 && k != 5).collect();
        let lambda = 0.3;
        let mut dense = h.to_dense();
        // the rank-one term c u u^T over one entry per view (one of them inactive: k = 5)
        let (c, u) = (0.7, vec![1, 5, 9, 13, 17]);
        for &i in &u {
            for &j in &u {
                dense[(i, j)] += c;
            }
        }
        let n = active.len();
        let mut m = nalgebra::DMatrix::<f64>::zeros(n, n);
        let mut b = DVector::<f64>::zeros(n);
        for (a, &ia) in active.iter().enumerate() {
            b[a] = -g[ia];
            for (c, &ic) in active.iter().enumerate() {
                m[(a, c)] = dense[(ia, ic)];
            }
            m[(a, a)] += lambda * dense[(ia, ia)] + 1e-12;
        }
        let want = m.cholesky().unwrap().solve(&b);
        let mut s = SparseSolver::default();
        let got = s.solve_damped(&h, &g, &active, lambda, Some(&(c, u.clone()))).unwrap();
        assert!((&got - &want).norm() < 1e-9 * want.norm(), "{got} vs {want}");
        // without the rank-one term the solution differs (the test sees the term)
        let plain = s.solve_damped(&h, &g, &active, lambda, None).unwrap();
        assert!((&plain - &want).norm() > 1e-3 * want.norm());
        // the symbolic factorisation is reused for the same active set, rebuilt for another
        let _ = s.solve_damped(&h, &g, &active, 1.0, None).unwrap();
        assert_eq!(s.symbolic_count, 1);
        let _ = s.solve_damped(&h, &g, &active[1..], 1.0, None).unwrap();
        assert_eq!(s.symbolic_count, 2);
    }
}
