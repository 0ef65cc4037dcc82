//! The radiance field's photometric term (SPEC.md section 7, `L_nerf`): the sampled edge pixels of every view,
//! rendered with their pose Jacobians at a coupling step and held as per-view Gauss-Newton quadratic models in the
//! pose; the input-pose test that switches the term off when the field has fitted the input poses.

use super::Problem;
use super::hessian::BlockHessian;
use super::samples::step_rng;
use crate::config::MvcgConfig;
use crate::geo::huber;
use crate::{MvcgError, ViewInput};
use nalgebra::{DVector, Matrix6, Vector6};
use nevstereo_geom::{Pose, ViewRenderer};
use rand::Rng;
use rayon::prelude::*;

/// The photometric term's state over the run: whether it is on (and why, or why not), the views' candidate pixels
/// and their held quadratic models.
pub(super) struct Photometric {
    /// Whether the term is active.
    pub(super) on: bool,
    /// Why the term is on or off.
    pub(super) note: String,
    /// Per view: the model of the latest coupling (None: not linearised, or dropped).
    models: Vec<Option<NerfModel>>,
    /// Per view: the candidate pixels ([`edge_pixels`]), empty when the term is off from the start.
    cands: Vec<Vec<u32>>,
}

/// What a coupling step logs ([`StepLog`](super::StepLog)'s `nerf_*` fields).
#[derive(Default)]
pub(super) struct CouplingLog {
    pub(super) pixels: Option<usize>,
    pub(super) views_input_preferred: Option<usize>,
    pub(super) input_loss_ratio: Option<f64>,
}

impl Photometric {
    /// Whether the term is available (a renderer, images, `lambda_nerf > 0`), and the views' candidate pixels.
    pub(super) fn new(views: &[ViewInput], renderer: Option<&dyn ViewRenderer>, cfg: &MvcgConfig) -> Self {
        let v = views.len();
        let have_images = views.iter().any(|x| x.image.is_some());
        let (on, note) = match (renderer, have_images) {
            (None, _) => (false, "photometric term off: no radiance field given".to_string()),
            (Some(_), false) => (false, "photometric term off: no images given".to_string()),
            (Some(_), true) if cfg.lambda_nerf == 0.0 => (false, "photometric term off: lambda_nerf = 0".to_string()),
            (Some(_), true) => (true, "photometric term on".to_string()),
        };
        let cands: Vec<Vec<u32>> = if on {
            views
                .par_iter()
                .map(|x| x.image.as_ref().map(|im| edge_pixels(im, cfg.nerf_edge_quantile)).unwrap_or_default())
                .collect()
        } else {
            vec![vec![]; v]
        };
        Self { on, note, models: vec![None; v], cands }
    }

    /// Drops the held models.
    pub(super) fn clear(&mut self) {
        self.models.iter_mut().for_each(|m| *m = None);
    }

    /// Relinearises the term at a coupling step (the current poses), or switches it off (the renderer has no pose
    /// Jacobians, or the input-pose test finds that the field has fitted the input poses).
    pub(super) fn couple(
        &mut self,
        prob: &Problem,
        views: &[ViewInput],
        renderer: Option<&dyn ViewRenderer>,
        poses: &[Pose],
        init_poses: &[Pose],
        step: usize,
    ) -> Result<CouplingLog, MvcgError> {
        let cfg = prob.cfg;
        let mut log = CouplingLog::default();
        match linearise_photometric(prob, views, renderer, poses, init_poses, &self.cands, step)? {
            None => {
                tracing::warn!("the renderer gives no pose Jacobians; photometric term switched off");
                self.on = false;
                self.note = "photometric term off: the renderer cannot differentiate with respect to the pose".into();
                self.clear();
            }
            Some(pm)
                if cfg.nerf_input_pose_test
                    && pm.tested >= 3
                    && pm.median_ratio.is_some_and(|r| r < cfg.nerf_input_pose_ratio) =>
            {
                let msg = format!(
                    "the field explains the moved views much better at their input poses than at the refined \
                     ones (median photometric loss ratio {:.2} < {}, {} of {} views lower at the input pose): \
                     it has fitted the input poses, so its photometric term would only pull the views back",
                    pm.median_ratio.unwrap_or(f64::NAN),
                    cfg.nerf_input_pose_ratio,
                    pm.input_preferred,
                    pm.tested
                );
                tracing::warn!("step {step}: {msg}; photometric term switched off");
                self.on = false;
                self.note = format!("photometric term off from step {step}: {msg}");
                self.clear();
                log.pixels = Some(0);
                log.views_input_preferred = Some(pm.input_preferred);
                log.input_loss_ratio = pm.median_ratio;
            }
            Some(pm) => {
                self.models = pm.models;
                log.pixels = Some(pm.pixels);
                log.views_input_preferred = Some(pm.input_preferred);
                log.input_loss_ratio = pm.median_ratio;
            }
        }
        Ok(log)
    }

    /// Adds the held models' gradient and Hessian to `(h, g)`; the models' loss (before `lambda_nerf`) when any
    /// model has weight.
    pub(super) fn add_to_system(
        &self,
        prob: &Problem,
        poses: &[Pose],
        h: &mut BlockHessian,
        g: &mut DVector<f64>,
    ) -> Option<f64> {
        let bsz = prob.bsz;
        let (ln, wn) = nerf_model_loss(&self.models, poses, prob.cfg);
        if wn > 0.0 {
            for (i, m) in self.models.iter().enumerate() {
                let Some(m) = m else { continue };
                let e = poses[i].compose(&m.pose.inverse()).log();
                let gr = m.g + m.h * e;
                for r in 0..6 {
                    g[i * bsz + r] += wn * m.w * gr[r];
                    for c in 0..6 {
                        h.add_diag(i, r, c, wn * m.w * m.h[(r, c)]);
                    }
                }
            }
            Some(ln)
        } else {
            None
        }
    }

    /// The held models' loss at `poses` (before `lambda_nerf`).
    pub(super) fn model_loss(&self, poses: &[Pose], cfg: &MvcgConfig) -> f64 {
        nerf_model_loss(&self.models, poses, cfg).0
    }
}

/// The photometric term of one view, linearised at a coupling step: the Gauss-Newton quadratic model
/// `l0 + g.e + 0.5 e'He` of the view's mean per-pixel Huber loss in the left pose offset `e = log(T pose^-1)`.
#[derive(Clone, Debug)]
struct NerfModel {
    pose: Pose,
    l0: f64,
    g: Vector6<f64>,
    h: Matrix6<f64>,
    /// Per-view weight (see [`MvcgConfig::nerf_view_weighting`]).
    w: f64,
}

/// `(weighted mean model loss, weight per view = lambda_nerf / sum of the view weights)` over the views with a model.
fn nerf_model_loss(models: &[Option<NerfModel>], poses: &[Pose], cfg: &MvcgConfig) -> (f64, f64) {
    let (mut sum, mut wsum) = (0.0, 0.0);
    for (i, m) in models.iter().enumerate() {
        let Some(m) = m else { continue };
        let e = poses[i].compose(&m.pose.inverse()).log();
        sum += m.w * (m.l0 + m.g.dot(&e) + 0.5 * e.dot(&(m.h * e)));
        wsum += m.w;
    }
    if wsum <= 0.0 { (0.0, 0.0) } else { (sum / wsum, cfg.lambda_nerf / wsum) }
}

/// Renders the sampled pixels of every refinable, non-gauge view with an image, with their pose Jacobians, and
/// builds the views' quadratic models. `Ok(None)`: the renderer cannot differentiate with respect to the pose.
#[allow(clippy::type_complexity)]
fn linearise_photometric(
    prob: &Problem,
    views: &[ViewInput],
    renderer: Option<&dyn ViewRenderer>,
    poses: &[Pose],
    init_poses: &[Pose],
    cands: &[Vec<u32>],
    step: usize,
) -> Result<Option<PhotometricModels>, MvcgError> {
    let cfg = prob.cfg;
    let rend = renderer.expect("photometric implies a renderer");
    let v = views.len();
    let active: Vec<usize> = (0..v)
        .filter(|&i| prob.refinable[i] && !prob.gauge[i] && views[i].image.is_some() && !cands[i].is_empty())
        .collect();
    // per view: None = the renderer has no Jacobians; Some(Ok((model, pixels used, loss ratio input / current
    // when tested)))
    type ViewResult = Option<Result<(Option<NerfModel>, usize, Option<f64>), String>>;
    let res: Vec<(usize, ViewResult)> = active
        .par_iter()
        .map(|&i| {
            let img = views[i].image.as_ref().expect("filtered above");
            let mut rng = step_rng(cfg.seed, step, i, 2);
            let w = img.width as usize;
            let pix: Vec<usize> =
                (0..cfg.nerf_pixels_per_view).map(|_| cands[i][rng.random_range(0..cands[i].len())] as usize).collect();
            let px: Vec<[f64; 2]> = pix.iter().map(|&k| [(k % w) as f64 + 0.5, (k / w) as f64 + 0.5]).collect();
            // a rendered pixel's residual and Huber (loss, weight); None where it is not usable (empty field,
            // non-finite)
            let residual = |rgb: &[f64; 3], acc: Option<f64>, k: usize| -> Option<([f64; 3], f64, f64)> {
                if acc.is_some_and(|a| a < cfg.nerf_min_acc) {
                    return None;
                }
                let t = img.pixel((k % w) as u32, (k / w) as u32);
                let res: [f64; 3] = std::array::from_fn(|c| rgb[c] - t[c] as f64);
                if !res.iter().all(|x| x.is_finite()) {
                    return None;
                }
                let (lp, wp) = huber((res[0] * res[0] + res[1] * res[1] + res[2] * res[2]).sqrt(), cfg.nerf_huber);
                Some((res, lp, wp))
            };
            let r = (|| -> ViewResult {
                let jac = match rend.photometric_pose_jacobians(&prob.cams[i], &poses[i], &px)? {
                    Ok(j) => j,
                    Err(e) => return Some(Err(e)),
                };
                let cur: Vec<Option<([f64; 3], f64, f64)>> = jac
                    .iter()
                    .zip(&pix)
                    .map(|(pj, &k)| {
                        if pj.jac.iter().flatten().all(|x| x.is_finite()) { residual(&pj.rgb, pj.acc, k) } else { None }
                    })
                    .collect();
                let mut pref = None;
                if cfg.nerf_input_pose_test && poses[i] != init_poses[i] {
                    let at_input = match rend.render_pixels(&prob.cams[i], &init_poses[i], &px)? {
                        Ok(j) => j,
                        Err(e) => return Some(Err(e)),
                    };
                    let (mut lc, mut li, mut n) = (0.0, 0.0, 0usize);
                    for ((c, (rgb, acc)), &k) in cur.iter().zip(&at_input).zip(&pix) {
                        if let (Some(c), Some(p)) = (c, residual(rgb, *acc, k)) {
                            lc += c.1;
                            li += p.1;
                            n += 1;
                        }
                    }
                    pref = (n > 0 && lc > 0.0).then(|| li / lc);
                }
                let (mut l, mut g, mut hm, mut n) = (0.0, Vector6::zeros(), Matrix6::zeros(), 0usize);
                for (pj, c) in jac.iter().zip(&cur) {
                    let Some((res, lp, wp)) = c else { continue };
                    l += lp;
                    for (row, rc) in pj.jac.iter().zip(res) {
                        let j = Vector6::from_column_slice(row);
                        g += j * (wp * rc);
                        hm += j * j.transpose() * *wp;
                    }
                    n += 1;
                }
                if n == 0 {
                    return Some(Ok((None, 0, pref)));
                }
                let nf = n as f64;
                Some(Ok((Some(NerfModel { pose: poses[i], l0: l / nf, g: g / nf, h: hm / nf, w: 1.0 }), n, pref)))
            })();
            (i, r)
        })
        .collect();
    let mut models: Vec<Option<NerfModel>> = vec![None; v];
    let mut used_total = 0usize;
    let mut ratios = vec![];
    for (i, r) in res {
        match r {
            None => return Ok(None),
            Some(Err(msg)) => return Err(MvcgError::Renderer { view: views[i].name.clone(), msg }),
            Some(Ok((m, used, ratio))) => {
                models[i] = m;
                used_total += used;
                ratios.extend(ratio);
            }
        }
    }
    let tested = ratios.len();
    let input_preferred = ratios.iter().filter(|r| **r <= 1.0).count();
    let median_ratio = upper_median(&mut ratios);
    if cfg.nerf_view_weighting {
        let mut ls: Vec<f64> = models.iter().flatten().map(|m| m.l0).collect();
        if let Some(med) = upper_median(&mut ls) {
            for m in models.iter_mut().flatten() {
                m.w = if m.l0 > med && m.l0 > 0.0 { med / m.l0 } else { 1.0 };
            }
        }
    }
    Ok(Some(PhotometricModels { models, pixels: used_total, tested, input_preferred, median_ratio }))
}

/// The element of rank `len / 2` (the upper median for an even count); `None` when empty.
fn upper_median(v: &mut [f64]) -> Option<f64> {
    let k = v.len() / 2;
    (!v.is_empty()).then(|| *v.select_nth_unstable_by(k, f64::total_cmp).1)
}

/// The photometric term's models at a coupling step ([`linearise_photometric`]).
struct PhotometricModels {
    /// Per view (None: no usable pixel, not refinable, the gauge).
    models: Vec<Option<NerfModel>>,
    /// Pixels used over all views.
    pixels: usize,
    /// Views tested by the input-pose test (moved from their input pose).
    tested: usize,
    /// Of those, views the field explains better at the input pose.
    input_preferred: usize,
    /// Median over the tested views of the photometric loss ratio input pose / current pose.
    median_ratio: Option<f64>,
}

/// Pixels (row-major indices, one-pixel border excluded) whose luminance gradient magnitude is at or above the
/// `quantile` of the image's; all interior pixels with quantile 0.
fn edge_pixels(img: &nevstereo_geom::Image<f32>, quantile: f64) -> Vec<u32> {
    let (w, h) = (img.width as usize, img.height as usize);
    if w < 3 || h < 3 {
        return vec![];
    }
    let lum = |x: usize, y: usize| {
        let p = img.pixel(x as u32, y as u32);
        0.299 * p[0] + 0.587 * p[1] + 0.114 * p[2]
    };
    let mut mag = Vec::with_capacity((w - 2) * (h - 2));
    for y in 1..h - 1 {
        for x in 1..w - 1 {
            let gx = lum(x + 1, y) - lum(x - 1, y);
            let gy = lum(x, y + 1) - lum(x, y - 1);
            mag.push(((y * w + x) as u32, (gx * gx + gy * gy).sqrt()));
        }
    }
    if quantile <= 0.0 {
        return mag.into_iter().map(|m| m.0).collect();
    }
    let mut sorted: Vec<f32> = mag.iter().map(|m| m.1).collect();
    let k = ((sorted.len() as f64 * quantile) as usize).min(sorted.len() - 1);
    sorted.select_nth_unstable_by(k, f32::total_cmp);
    let thr = sorted[k];
    mag.into_iter().filter(|m| m.1 >= thr && m.1 > 0.0).map(|m| m.0).collect()
}
