//! The trained field: parameters, scene normalisation, checkpoints (safetensors + JSON), rendering of rays
//! and full images, and the [`ViewRenderer`] implementation with the photometric pose gradient.

use crate::config::FieldConfig;
use crate::model::{Mode, Model, Rays, Workspace};
use nalgebra::{Matrix3, Vector3, Vector6};
use nevstereo_geom::{
    DepthMap, DepthPrior, Image, Pinhole, PixelPoseJacobian, Pose, PoseGradient, RenderedView, ViewRenderer,
};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// Checkpoint format version; loading another version is an error.
pub const CHECKPOINT_VERSION: u32 = 1;

/// Errors of the field.
#[derive(Debug, thiserror::Error)]
pub enum FieldError {
    /// Bad configuration.
    #[error(transparent)]
    Config(#[from] crate::config::ConfigError),
    /// Bad training or rendering input.
    #[error("{0}")]
    Input(String),
    /// A checkpoint problem, naming the file.
    #[error("checkpoint {path}: {msg}")]
    Checkpoint {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        msg: String,
    },
    /// Writing a checkpoint file failed (the I/O error names the file).
    #[error("writing the checkpoint: {0}")]
    CheckpointWrite(nevstereo_io::IoError),
    /// Training produced a non-finite loss or gradient; the step was not applied.
    #[error(
        "field training diverged at iteration {step}: {what} (the last periodic checkpoint, if any, is kept; a \
         lower field.lr_init may help)"
    )]
    Diverged {
        /// The iteration (1-based).
        step: u64,
        /// What was not finite.
        what: String,
    },
    /// The backend could not be set up (no adapter for `backend = "gpu"`, buffers beyond the adapter's limits).
    #[error("field backend: {0}")]
    Backend(String),
    /// The backend failed during training (device lost, out of memory); the step was not applied.
    #[error(
        "field training failed on the GPU at iteration {step}: {msg} (the last periodic checkpoint, if any, is \
         kept; resume from it, with a smaller field.batch_rays if the device ran out of memory)"
    )]
    Device {
        /// The iteration (1-based).
        step: u64,
        /// The backend's error and the step's buffer sizes.
        msg: String,
    },
    /// [`crate::Callbacks::stop`] asked training to stop (an interrupt); nothing was saved.
    #[error("field training stopped at iteration {step} of {iters}: interrupted")]
    Stopped {
        /// Iterations done.
        step: u64,
        /// Iterations asked for.
        iters: usize,
    },
}

/// The similarity from the input world frame to the field's normalised frame: `x_n = scale * R (x - center)`
/// (ZipNeRF's `transform_poses_pca`: recentre, PCA-rotate, scale camera centres into [-1, 1]^3).
#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq)]
pub struct Normalization {
    /// Mean camera centre (world).
    pub center: [f64; 3],
    /// Rotation, row-major.
    pub rotation: [[f64; 3]; 3],
    /// Scale.
    pub scale: f64,
}

impl Normalization {
    /// Identity.
    pub fn identity() -> Self {
        Self { center: [0.0; 3], rotation: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]], scale: 1.0 }
    }
    /// PCA normalisation of camera centres.
    pub fn from_centers(centers: &[Vector3<f64>]) -> Self {
        if centers.is_empty() {
            return Self::identity();
        }
        let n = centers.len() as f64;
        let c = centers.iter().fold(Vector3::zeros(), |a, b| a + b) / n;
        let mut cov = Matrix3::zeros();
        for p in centers {
            let d = p - c;
            cov += d * d.transpose();
        }
        let eig = nalgebra::SymmetricEigen::new(cov);
        let mut idx = [0usize, 1, 2];
        idx.sort_by(|&a, &b| eig.eigenvalues[b].total_cmp(&eig.eigenvalues[a]));
        let mut r = Matrix3::zeros();
        for (row, &i) in idx.iter().enumerate() {
            let v = eig.eigenvectors.column(i);
            for k in 0..3 {
                r[(row, k)] = v[k];
            }
        }
        if r.determinant() < 0.0 {
            for k in 0..3 {
                r[(2, k)] = -r[(2, k)];
            }
        }
        let mut m: f64 = 0.0;
        for p in centers {
            let q = r * (p - c);
            m = m.max(q.abs().max());
        }
        let scale = if m > 1e-9 { 1.0 / m } else { 1.0 };
        let mut rot = [[0.0; 3]; 3];
        for i in 0..3 {
            for k in 0..3 {
                rot[i][k] = r[(i, k)];
            }
        }
        Self { center: [c.x, c.y, c.z], rotation: rot, scale }
    }
    /// Rotation matrix.
    pub fn r(&self) -> Matrix3<f64> {
        Matrix3::from_fn(|i, k| self.rotation[i][k])
    }
    /// World point -> normalised.
    pub fn point(&self, x: &Vector3<f64>) -> Vector3<f64> {
        self.r() * (x - Vector3::from(self.center)) * self.scale
    }
}

/// A trained (or training) field.
#[derive(Clone, Debug)]
pub struct TrainedField {
    /// Configuration.
    pub config: FieldConfig,
    /// Network shapes.
    pub model: Model,
    /// Flat parameters (layout of [`Model`]).
    pub params: Vec<f32>,
    /// Scene normalisation.
    pub norm: Normalization,
    /// Iterations done.
    pub step: u64,
    /// Adam moments (for resuming), when kept.
    pub adam: Option<(Vec<f32>, Vec<f32>)>,
    /// The GPU renderer chosen by [`TrainedField::use_backend`] (a copy of `params` on the device), or `None`:
    /// the CPU renders.
    pub(crate) device: Option<std::sync::Arc<crate::device_render::DeviceRenderer>>,
}

#[derive(Serialize, Deserialize)]
struct Meta {
    format: String,
    version: u32,
    step: u64,
    normalization: Normalization,
    config: FieldConfig,
    n_params: usize,
}

/// Rendered rays (in world units).
#[derive(Clone, Debug, Default)]
pub struct RayRender {
    /// Colours.
    pub rgb: Vec<[f32; 3]>,
    /// Median distance along the ray (world units).
    pub median: Vec<f32>,
    /// Expected distance (world units).
    pub expected: Vec<f32>,
    /// Accumulation.
    pub acc: Vec<f32>,
}

/// Rays per rendering batch.
const RENDER_BATCH: usize = crate::memory::RENDER_BATCH as usize;

impl TrainedField {
    /// A fresh, initialised field.
    pub fn new(config: &FieldConfig, norm: Normalization) -> Result<Self, FieldError> {
        config.validate()?;
        let model = Model::new(config);
        let params = model.init_params(config.seed);
        Ok(Self { config: config.clone(), model, params, norm, step: 0, adam: None, device: None })
    }

    /// World rays of pixels (continuous positions) -> normalised rays.
    pub fn rays(&self, cam: &Pinhole, pose: &Pose, pixels: &[[f64; 2]]) -> Rays {
        let r = self.norm.r();
        let o = self.norm.point(&pose.t);
        let radius = (0.5 * (1.0 / cam.fx + 1.0 / cam.fy) * 2.0 / 12f64.sqrt()) as f32;
        let mut rays = Rays::default();
        for p in pixels {
            let (_, d) = cam.ray(pose, p[0], p[1]);
            let dn = r * d;
            rays.o.push([o.x as f32, o.y as f32, o.z as f32]);
            rays.d.push([dn.x as f32, dn.y as f32, dn.z as f32]);
            rays.radius.push(radius);
            rays.prior.push([f32::NAN; 2]);
        }
        rays
    }

    /// Renders normalised rays in batches (evaluation mode).
    pub fn render_rays(&self, rays: &Rays) -> RayRender {
        if let Some(d) = &self.device
            && let Some(mut out) = d.or_log(|d| d.render_rays(rays))
        {
            let inv = 1.0 / self.norm.scale as f32;
            out.median.iter_mut().chain(out.expected.iter_mut()).for_each(|v| *v *= inv);
            return out;
        }
        let mut ws = Workspace::new(&self.model, RENDER_BATCH.min(rays.len().max(1)));
        let mut out = RayRender::default();
        let inv = 1.0 / self.norm.scale as f32;
        for start in (0..rays.len()).step_by(RENDER_BATCH) {
            let end = (start + RENDER_BATCH).min(rays.len());
            let sub = rays.slice(start, end);
            ws.forward(&self.model, &self.params, &sub, None, Mode::Eval);
            out.rgb.extend_from_slice(&ws.out.rgb);
            out.acc.extend_from_slice(&ws.out.acc);
            out.median.extend(ws.out.median.iter().map(|v| v * inv));
            out.expected.extend(ws.out.expected.iter().map(|v| v * inv));
        }
        out
    }

    /// Renders a full image (RGB, median and expected depth along the optical axis, accumulation), in tiles
    /// of rows; each tile's rays are processed in parallel.
    pub fn render_view(&self, cam: &Pinhole, pose: &Pose) -> RenderedView {
        self.render_prior_checked(cam, pose, None)
    }

    /// [`TrainedField::render_view`] with a depth prior (d^ and sigma along the optical axis, on `cam`'s grid):
    /// with `depth_guided` on, the NeRF level samples the truncated Gaussian around d^ (docs/method.md section 9) at
    /// the pixels that have a prior, and the proposals elsewhere. A prior of another size is an error.
    pub fn render_view_with_prior(
        &self,
        cam: &Pinhole,
        pose: &Pose,
        prior: Option<&DepthPrior>,
    ) -> Result<RenderedView, FieldError> {
        if let Some(p) = prior
            && (!p.depth.same_size(&p.sigma) || p.depth.width != cam.width || p.depth.height != cam.height)
        {
            return Err(FieldError::Input(format!(
                "depth prior is {}x{} (sigma {}x{}) but the camera {}x{}",
                p.depth.width, p.depth.height, p.sigma.width, p.sigma.height, cam.width, cam.height
            )));
        }
        Ok(self.render_prior_checked(cam, pose, prior))
    }

    fn render_prior_checked(&self, cam: &Pinhole, pose: &Pose, prior: Option<&DepthPrior>) -> RenderedView {
        let (w, h) = (cam.width, cam.height);
        let mut pixels = Vec::with_capacity((w * h) as usize);
        for y in 0..h {
            for x in 0..w {
                pixels.push([x as f64 + 0.5, y as f64 + 0.5]);
            }
        }
        let mut rays = self.rays(cam, pose, &pixels);
        if let Some(pr) = prior {
            let fwd = pose.forward();
            let s = self.norm.scale as f32;
            for (i, p) in pixels.iter().enumerate() {
                let (dz, sz) = (pr.depth.data[i], pr.sigma.data[i]);
                if dz.is_finite() && dz > 0.0 && sz.is_finite() && sz > 0.0 {
                    let (_, d) = cam.ray(pose, p[0], p[1]);
                    let cz = d.dot(&fwd).max(1e-6) as f32;
                    rays.prior[i] = [dz / cz * s, sz / cz * s];
                }
            }
        }
        let out = self.render_rays(&rays);
        let mut rgb = Image::new(w, h, 3);
        let mut depth: DepthMap = Image::new(w, h, 1);
        let mut exp: DepthMap = Image::new(w, h, 1);
        let mut acc = Image::new(w, h, 1);
        let fwd = pose.forward();
        for (i, p) in pixels.iter().enumerate() {
            let (_, d) = cam.ray(pose, p[0], p[1]);
            let cz = d.dot(&fwd) as f32; // distance along the unit ray -> depth along the optical axis
            rgb.data[i * 3..i * 3 + 3].copy_from_slice(&out.rgb[i]);
            depth.data[i] = if out.median[i].is_finite() { out.median[i] * cz } else { f32::NAN };
            exp.data[i] =
                if out.expected[i].is_finite() && out.acc[i] > 1e-3 { out.expected[i] * cz } else { f32::NAN };
            acc.data[i] = out.acc[i];
        }
        RenderedView { rgb, depth, expected_depth: Some(exp), accumulation: Some(acc) }
    }

    /// Photometric loss `mean_p |render(p) - target(p)|^2` (sum over channels) of pixels at `pose` and its
    /// gradient with respect to the left increment `exp(xi) * pose`, through ray origins and directions (the
    /// sample intervals held fixed, as they are stop-gradient in training).
    pub fn pose_gradient(
        &self,
        cam: &Pinhole,
        pose: &Pose,
        pixels: &[[f64; 2]],
        target: &[[f32; 3]],
    ) -> Result<PoseGradient, FieldError> {
        if pixels.len() != target.len() || pixels.is_empty() {
            return Err(FieldError::Input(format!("{} pixels but {} targets", pixels.len(), target.len())));
        }
        let rays = self.rays(cam, pose, pixels);
        let mut grad = Vector6::zeros();
        let mut loss = 0.0f64;
        let n = pixels.len() as f64;
        let add = |grad: &mut Vector6<f64>, row: [f64; 6]| {
            for k in 0..6 {
                grad[k] += row[k];
            }
        };
        // the loss terms of rendered colours `rgb` of pixels `start..` and their colour gradients
        let residual = |loss: &mut f64, start: usize, rgb: &mut dyn Iterator<Item = [f32; 3]>| -> Vec<[f32; 3]> {
            rgb.enumerate()
                .map(|(i, q)| {
                    std::array::from_fn(|c| {
                        let e = (q[c] - target[start + i][c]) as f64;
                        *loss += e * e / n;
                        (2.0 * e / n) as f32
                    })
                })
                .collect()
        };
        if let Some(d) = &self.device {
            let mut dloss = 0.0f64;
            let got = d.or_log(|d| {
                d.backward_batches(&rays, |start, outs| {
                    vec![residual(&mut dloss, start, &mut outs.iter().map(|o| o.rgb))]
                })
            });
            if let Some(per_ray) = got {
                for (i, v) in per_ray.iter().enumerate() {
                    add(&mut grad, self.pose_row(cam, pose, pixels[i], v[0]));
                }
                return Ok(PoseGradient { loss: dloss, grad });
            }
        }
        let mut ws = Workspace::new(&self.model, RENDER_BATCH.min(pixels.len()));
        for start in (0..pixels.len()).step_by(RENDER_BATCH) {
            let end = (start + RENDER_BATCH).min(pixels.len());
            let sub = rays.slice(start, end);
            ws.forward(&self.model, &self.params, &sub, None, Mode::Eval);
            let g = residual(&mut loss, start, &mut ws.out.rgb[..end - start].iter().copied());
            let gr = ws.backward_rays(&self.model, &self.params, &sub, &g);
            for (i, v) in gr.into_iter().enumerate() {
                add(&mut grad, self.pose_row(cam, pose, pixels[start + i], v));
            }
        }
        Ok(PoseGradient { loss, grad })
    }

    /// The gradient with respect to the left increment `exp(xi) * pose` (translation, then rotation) of a
    /// pixel's normalised ray gradients `(d / d o_n, d / d d_n)`.
    fn pose_row(&self, cam: &Pinhole, pose: &Pose, pixel: [f64; 2], (go, gd): ([f64; 3], [f64; 3])) -> [f64; 6] {
        let (r, s) = (self.norm.r(), self.norm.scale);
        let (_, dw) = cam.ray(pose, pixel[0], pixel[1]);
        // o_n = s R (o - c), d_n = R d  ->  world gradients
        let gow = r.transpose() * Vector3::from(go) * s;
        let gdw = r.transpose() * Vector3::from(gd);
        // left increment: do = rho + phi x o, dd = phi x d
        let gphi = pose.t.cross(&gow) + dw.cross(&gdw);
        [gow[0], gow[1], gow[2], gphi[0], gphi[1], gphi[2]]
    }

    /// The render of each pixel at `pose` and its colour Jacobian with respect to the left increment
    /// `exp(xi) * pose` (one backward pass per channel, through ray origins and directions with the sample
    /// intervals held fixed, as in [`TrainedField::pose_gradient`]: `grad = 2/n sum_p J_p^T (rgb_p - target_p)`).
    pub fn pose_jacobians(
        &self,
        cam: &Pinhole,
        pose: &Pose,
        pixels: &[[f64; 2]],
    ) -> Result<Vec<PixelPoseJacobian>, FieldError> {
        if pixels.is_empty() {
            return Err(FieldError::Input("no pixels".into()));
        }
        let rays = self.rays(cam, pose, pixels);
        let mut out = Vec::with_capacity(pixels.len());
        if let Some(d) = &self.device {
            let got = d.or_log(|d| {
                d.backward_batches(&rays, |_, outs| {
                    for o in outs {
                        out.push(PixelPoseJacobian {
                            rgb: o.rgb.map(|v| v as f64),
                            jac: [[0.0; 6]; 3],
                            acc: Some(o.acc as f64),
                        });
                    }
                    (0..3)
                        .map(|c| (0..outs.len()).map(|_| std::array::from_fn(|k| (k == c) as u8 as f32)).collect())
                        .collect()
                })
            });
            if let Some(per_ray) = got {
                for (i, v) in per_ray.into_iter().enumerate() {
                    for (c, g) in v.into_iter().enumerate() {
                        out[i].jac[c] = self.pose_row(cam, pose, pixels[i], g);
                    }
                }
                return Ok(out);
            }
            out.clear();
        }
        let mut ws = Workspace::new(&self.model, RENDER_BATCH.min(pixels.len()));
        for start in (0..pixels.len()).step_by(RENDER_BATCH) {
            let end = (start + RENDER_BATCH).min(pixels.len());
            let sub = rays.slice(start, end);
            let base = out.len();
            for c in 0..3 {
                // a fresh forward pass per channel: the backward pass overwrites the workspace's buffers
                ws.forward(&self.model, &self.params, &sub, None, Mode::Eval);
                if c == 0 {
                    for i in 0..end - start {
                        let q = ws.out.rgb[i];
                        out.push(PixelPoseJacobian {
                            rgb: [q[0] as f64, q[1] as f64, q[2] as f64],
                            jac: [[0.0; 6]; 3],
                            acc: Some(ws.out.acc[i] as f64),
                        });
                    }
                }
                let mut g = vec![[0.0f32; 3]; end - start];
                g.iter_mut().for_each(|x| x[c] = 1.0);
                let gr = ws.backward_rays(&self.model, &self.params, &sub, &g);
                for (i, v) in gr.into_iter().enumerate() {
                    out[base + i].jac[c] = self.pose_row(cam, pose, pixels[start + i], v);
                }
            }
        }
        Ok(out)
    }

    /// Writes `field.safetensors` and `field.json` into `dir` (atomically).
    pub fn save(&self, dir: &Path) -> Result<(), FieldError> {
        let err = |p: &Path, m: String| FieldError::Checkpoint { path: p.to_path_buf(), msg: m };
        std::fs::create_dir_all(dir).map_err(|e| err(dir, e.to_string()))?;
        let mut tensors: Vec<(String, Vec<u8>, usize)> = vec![];
        for (name, a, b) in self.model.tensors() {
            tensors.push((name.clone(), bytemuck::cast_slice(&self.params[a..b]).to_vec(), b - a));
            if let Some((m, v)) = &self.adam {
                tensors.push((format!("adam_m.{name}"), bytemuck::cast_slice(&m[a..b]).to_vec(), b - a));
                tensors.push((format!("adam_v.{name}"), bytemuck::cast_slice(&v[a..b]).to_vec(), b - a));
            }
        }
        let views: Vec<(String, safetensors::tensor::TensorView<'_>)> = tensors
            .iter()
            .map(|(n, bytes, len)| {
                let v = safetensors::tensor::TensorView::new(safetensors::Dtype::F32, vec![*len], bytes)
                    .map_err(|e| err(dir, e.to_string()))?;
                Ok((n.clone(), v))
            })
            .collect::<Result<_, FieldError>>()?;
        let st = dir.join("field.safetensors");
        let bytes = safetensors::serialize(views, None).map_err(|e| err(&st, e.to_string()))?;
        nevstereo_io::write_atomic(&st, &bytes).map_err(FieldError::CheckpointWrite)?;
        let meta = Meta {
            format: "nevstereo-field".into(),
            version: CHECKPOINT_VERSION,
            step: self.step,
            normalization: self.norm,
            config: self.config.clone(),
            n_params: self.model.n_params,
        };
        let js = dir.join("field.json");
        let text = serde_json::to_string_pretty(&meta).map_err(|e| err(&js, e.to_string()))?;
        nevstereo_io::write_atomic(&js, text.as_bytes()).map_err(FieldError::CheckpointWrite)?;
        Ok(())
    }

    /// Loads a checkpoint folder written by [`TrainedField::save`] (or its `field.json`); checks the format,
    /// the version and that every tensor matches the configuration.
    pub fn load(path: &Path) -> Result<Self, FieldError> {
        let dir =
            if path.is_file() { path.parent().unwrap_or(Path::new(".")).to_path_buf() } else { path.to_path_buf() };
        let js = dir.join("field.json");
        let err = |p: &Path, m: String| FieldError::Checkpoint { path: p.to_path_buf(), msg: m };
        let text = std::fs::read_to_string(&js).map_err(|e| err(&js, e.to_string()))?;
        let meta: Meta = serde_json::from_str(&text).map_err(|e| err(&js, format!("not a field checkpoint: {e}")))?;
        if meta.format != "nevstereo-field" {
            return Err(err(&js, format!("format '{}' is not 'nevstereo-field'", meta.format)));
        }
        if meta.version != CHECKPOINT_VERSION {
            return Err(err(
                &js,
                format!("checkpoint version {} but this build reads version {CHECKPOINT_VERSION}", meta.version),
            ));
        }
        meta.config.validate().map_err(|e| err(&js, e.to_string()))?;
        let model = Model::new(&meta.config);
        if model.n_params != meta.n_params {
            return Err(err(
                &js,
                format!("config gives {} parameters, checkpoint says {}", model.n_params, meta.n_params),
            ));
        }
        let st = dir.join("field.safetensors");
        let bytes = std::fs::read(&st).map_err(|e| err(&st, e.to_string()))?;
        let tens = safetensors::SafeTensors::deserialize(&bytes).map_err(|e| err(&st, e.to_string()))?;
        let names: HashMap<String, ()> = tens.names().into_iter().map(|n| (n.to_string(), ())).collect();
        let mut params = vec![0.0f32; model.n_params];
        let has_adam = names.keys().any(|n| n.starts_with("adam_m."));
        let mut m = vec![0.0f32; if has_adam { model.n_params } else { 0 }];
        let mut v = vec![0.0f32; if has_adam { model.n_params } else { 0 }];
        for (name, a, b) in model.tensors() {
            let read = |key: &str, dst: &mut [f32]| -> Result<(), FieldError> {
                let t = tens.tensor(key).map_err(|_| err(&st, format!("tensor '{key}' missing")))?;
                if t.dtype() != safetensors::Dtype::F32 || t.shape() != [b - a] {
                    return Err(err(
                        &st,
                        format!("tensor '{key}' has shape {:?}, the config needs [{}]", t.shape(), b - a),
                    ));
                }
                for (d, c) in dst.iter_mut().zip(t.data().chunks_exact(4)) {
                    *d = f32::from_le_bytes([c[0], c[1], c[2], c[3]]);
                }
                Ok(())
            };
            read(&name, &mut params[a..b])?;
            if let Some(i) = params[a..b].iter().position(|p| !p.is_finite()) {
                return Err(err(
                    &st,
                    format!(
                        "tensor '{name}' has a non-finite value ({} at index {i}): the training diverged",
                        params[a + i]
                    ),
                ));
            }
            if has_adam {
                read(&format!("adam_m.{name}"), &mut m[a..b])?;
                read(&format!("adam_v.{name}"), &mut v[a..b])?;
            }
        }
        Ok(Self {
            config: meta.config,
            model,
            params,
            norm: meta.normalization,
            step: meta.step,
            adam: if has_adam { Some((m, v)) } else { None },
            device: None,
        })
    }

    /// The same field rendering `scale` times the samples per ray of every level (rounded, at least 2 each; the
    /// parameters are shared in value, the sample counts are not part of them): a cheaper renderer whose
    /// proposals resolve the ray more coarsely. `scale` must be in (0, 1].
    pub fn with_sample_scale(&self, scale: f64) -> Result<Self, FieldError> {
        if !(scale > 0.0 && scale <= 1.0) {
            return Err(FieldError::Input(format!("sample scale {scale} must be in (0, 1]")));
        }
        let n = |k: usize| ((k as f64 * scale).round() as usize).clamp(2.min(k), k);
        let mut config = self.config.clone();
        config.proposal_samples = config.proposal_samples.iter().map(|&k| n(k)).collect();
        config.nerf_samples = n(config.nerf_samples);
        config.validate()?;
        let model = Model::new(&config);
        if model.n_params != self.model.n_params {
            return Err(FieldError::Input(format!(
                "sample scale {scale}: the network has {} parameters, the field {}",
                model.n_params, self.model.n_params
            )));
        }
        let mut f = Self {
            config,
            model,
            params: self.params.clone(),
            norm: self.norm,
            step: self.step,
            adam: None,
            device: None,
        };
        if let Some(d) = &self.device {
            // the device's parameters are the same; only the batch's buffers depend on the sample counts
            f.device = Some(std::sync::Arc::new(d.with_model(&f.model, &f.params)?));
        }
        Ok(f)
    }

    /// Renders on the backend of `choice` from now on (`auto`: a hardware GPU when there is one, else the CPU;
    /// `gpu`: any adapter, the software one included; `cpu`), with the parameters as they are now (a later
    /// change to `params` needs another call). What was chosen goes to the log and is returned (for reports).
    pub fn use_backend(&mut self, choice: crate::config::BackendChoice) -> Result<String, FieldError> {
        let (device, what) = crate::device_render::device_renderer(choice, &self.model, &self.params)?;
        self.device = device.map(std::sync::Arc::new);
        tracing::info!("the field renders on {what}");
        Ok(what)
    }

    /// Whether renders run on a GPU ([`TrainedField::use_backend`]).
    pub fn renders_on_gpu(&self) -> bool {
        self.device.is_some()
    }

    /// Depth (along the optical axis) to field-distance conversion helper: normalised distance of a
    /// world-space distance.
    pub fn to_normalized_distance(&self, world: f64) -> f64 {
        world * self.norm.scale
    }
}

impl ViewRenderer for TrainedField {
    fn render(&self, cam: &Pinhole, pose: &Pose) -> Result<RenderedView, String> {
        Ok(self.render_view(cam, pose))
    }
    fn render_with_prior(
        &self,
        cam: &Pinhole,
        pose: &Pose,
        prior: Option<&DepthPrior>,
    ) -> Result<RenderedView, String> {
        self.render_view_with_prior(cam, pose, prior).map_err(|e| e.to_string())
    }
    fn photometric_pose_jacobians(
        &self,
        cam: &Pinhole,
        pose: &Pose,
        pixels: &[[f64; 2]],
    ) -> Option<Result<Vec<PixelPoseJacobian>, String>> {
        Some(self.pose_jacobians(cam, pose, pixels).map_err(|e| e.to_string()))
    }
    fn render_pixels(
        &self,
        cam: &Pinhole,
        pose: &Pose,
        pixels: &[[f64; 2]],
    ) -> Option<Result<Vec<nevstereo_geom::PixelColour>, String>> {
        // the forward pass only (the same evaluation-mode render as `pose_jacobians`' colours)
        let out = self.render_rays(&self.rays(cam, pose, pixels));
        Some(Ok(out
            .rgb
            .iter()
            .zip(&out.acc)
            .map(|(c, a)| ([c[0] as f64, c[1] as f64, c[2] as f64], Some(*a as f64)))
            .collect()))
    }
}
