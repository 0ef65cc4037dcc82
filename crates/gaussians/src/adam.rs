//! Adam with one learning rate per parameter group (betas 0.9 / 0.999, eps 1e-15 as in the Inria code and
//! gsplat). The moments are [`Gaussians`] of the same shape as the parameters, so densification edits them
//! alongside (new Gaussians start with zero moments, as in gsplat).

use crate::model::Gaussians;

/// Adam state.
#[derive(Clone, Debug)]
pub struct Adam {
    pub m: Gaussians,
    pub v: Gaussians,
    pub step: u64,
    pub beta1: f64,
    pub beta2: f64,
    pub eps: f64,
}

impl Adam {
    /// Zero moments for `params`.
    pub fn new(params: &Gaussians) -> Self {
        Adam { m: params.zeros_like(), v: params.zeros_like(), step: 0, beta1: 0.9, beta2: 0.999, eps: 1e-15 }
    }
    /// One step with the learning rates `lr` (in the order of [`crate::model::GROUPS`]).
    pub fn step(&mut self, params: &mut Gaussians, grad: &Gaussians, lr: [f64; 6]) {
        self.step += 1;
        let bc1 = 1.0 - self.beta1.powi(self.step as i32);
        let bc2 = 1.0 - self.beta2.powi(self.step as i32);
        let (b1, b2, eps) = (self.beta1, self.beta2, self.eps);
        let pg = params.groups_mut();
        let gg = grad.groups();
        let mg = self.m.groups_mut();
        let vg = self.v.groups_mut();
        for ((((p, g), m), v), lr) in pg.into_iter().zip(gg).zip(mg).zip(vg).zip(lr) {
            assert_eq!(p.len(), g.len(), "Adam: gradient shape");
            assert_eq!(p.len(), m.len(), "Adam: moment shape");
            let step = lr / bc1;
            for i in 0..p.len() {
                m[i] = b1 * m[i] + (1.0 - b1) * g[i];
                v[i] = b2 * v[i] + (1.0 - b2) * g[i] * g[i];
                p[i] -= step * m[i] / ((v[i] / bc2).sqrt() + eps);
            }
        }
    }
}
