//! The depth guidance of a refined 3DGS backbone: a loss on the supervisory depth d^ weighted by its sigma
//! (docs/method.md section 9 for the field; this is its 3DGS counterpart) **[defined here]**.
//!
//! Per pixel with a prior (d^ and sigma finite and positive) and an accumulated opacity `A >= MIN_ALPHA`, the
//! expected depth `D = S / A` (`S` the blended depth sum) enters the pseudo-Huber loss of the residual in
//! units of sigma, `rho(r) = sqrt(1 + r^2) - 1`, `r = (D - d^) / sigma`: quadratic within about one sigma,
//! linear beyond it (a wrong d^ pulls with a bounded force), so a confident d^ (small sigma) pulls harder.
//! The loss is `weight / N * sum rho(r)` over the `N` pixels of the image (the colour loss is a mean over the
//! image too).

/// Pixels whose accumulated opacity is below this have no defined expected depth and are not supervised.
pub const MIN_ALPHA: f64 = 0.05;

/// A per-pixel depth prior (row-major, the image's pixel grid): d^ and sigma in metres.
#[derive(Clone, Debug)]
pub struct DepthTarget {
    pub depth: Vec<f32>,
    pub sigma: Vec<f32>,
}

impl DepthTarget {
    /// Whether pixel `p` has a prior.
    pub fn valid(&self, p: usize) -> bool {
        let (d, s) = (self.depth[p], self.sigma[p]);
        d.is_finite() && d > 0.0 && s.is_finite() && s > 0.0
    }
}

/// The loss and its gradients with respect to the blended depth sum `S` and the accumulated opacity `A` of
/// every pixel, for the blended depth sums `dsum` and final transmittances `final_t` of a forward pass.
pub fn depth_loss(dsum: &[f64], final_t: &[f64], target: &DepthTarget, weight: f64) -> (f64, Vec<f64>, Vec<f64>) {
    let n = dsum.len();
    assert!(final_t.len() == n && target.depth.len() == n && target.sigma.len() == n, "depth_loss: sizes");
    let mut g_s = vec![0.0; n];
    let mut g_a = vec![0.0; n];
    let mut loss = 0.0;
    if n == 0 || weight == 0.0 {
        return (0.0, g_s, g_a);
    }
    let k = weight / n as f64;
    for p in 0..n {
        let a = 1.0 - final_t[p];
        if a < MIN_ALPHA || !target.valid(p) {
            continue;
        }
        let d = dsum[p] / a;
        let sigma = target.sigma[p] as f64;
        let r = (d - target.depth[p] as f64) / sigma;
        let q = (1.0 + r * r).sqrt();
        loss += k * (q - 1.0);
        let g_d = k * r / q / sigma;
        g_s[p] = g_d / a;
        g_a[p] = -g_d * d / a;
    }
    (loss, g_s, g_a)
}
