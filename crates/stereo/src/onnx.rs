//! Learned stereo models through ONNX Runtime (the `ort` crate, library loaded at run time).
//!
//! The FoundationStereo contract (docs/method.md section 6): inputs `left`, `right` of shape (1, 3, H, W), float32 RGB in
//! 0..255 (normalised inside the model); output `disp` (1, 1, H, W), left-view disparity in pixels.
//! - Models with dynamic H and W get the pair replicate-padded to a multiple of [`OnnxConfig::pad_multiple`]
//!   (32), split evenly between the two sides as FoundationStereo's `InputPadder`; the padding is cropped after.
//! - Models exported at a fixed size get the pair padded to that size when it fits (or with
//!   [`FixedSize::Resize`] always) or resized (bilinear) to it; a resized disparity is resized back and
//!   multiplied by `width / model_width`.
//! - FP16 models (float16 inputs and output) are fed and read in half precision.
//! - The CUDA execution provider is used when the library offers it ([`OnnxConfig::cuda`]).
//!
//! Adapters for other models ([`Adapter`]): CREStereo-style models (two inputs, RGB 0..255, output
//! (1, 2, H, W) whose channel 0 is the disparity) and RAFT-Stereo (output = x flow = minus the disparity).
//!
//! The library is found in this order: [`OnnxConfig::ort_lib`] (the `--ort-lib` flag), `ORT_DYLIB_PATH`, the
//! `onnxruntime` Python wheel (`python3 -c "import onnxruntime"`). Loading goes through `ort::init_from`, which
//! returns an error instead of panicking when the file is not a usable ONNX Runtime.

use crate::{Disparity, Matcher, PixelState, StereoError, check_pair};
use half::f16;
use nevstereo_geom::Image;
use ort::session::Session;
use ort::session::builder::GraphOptimizationLevel;
use ort::value::{TensorElementType, TensorRef, ValueType};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::sync::Mutex;

/// How a model's inputs and output are interpreted.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Adapter {
    /// FoundationStereo when the model has inputs `left`, `right` and an output `disp`; otherwise the first two
    /// inputs are left and right and channel 0 of the first output is the disparity (CREStereo style).
    #[default]
    Auto,
    /// Inputs `left`, `right`; output `disp` (1, 1, H, W).
    FoundationStereo,
    /// Two inputs (left, right) in that order, RGB 0..255; output (1, 2, H, W) or (1, 1, H, W), channel 0.
    CreStereo,
    /// Two inputs (left, right), RGB 0..255; output the x flow (1, 1 or 2, H, W), disparity = -flow.
    RaftStereo,
}

/// What to do with a model exported at a fixed input size.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum FixedSize {
    /// Pad when the pair fits inside the model size, resize otherwise.
    #[default]
    Auto,
    /// Always pad (an error when the pair is larger than the model size).
    Pad,
    /// Always resize to the model size.
    Resize,
}

/// Parameters of [`OnnxMatcher`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct OnnxConfig {
    /// The ONNX Runtime library file (`libonnxruntime.so.*`); `None` = `ORT_DYLIB_PATH`, then the Python wheel.
    pub ort_lib: Option<PathBuf>,
    /// Model contract.
    pub adapter: Adapter,
    /// Dynamic-size models get H and W padded to a multiple of this (FoundationStereo: 32).
    pub pad_multiple: u32,
    /// Fixed-size models: pad or resize.
    pub fixed_size: FixedSize,
    /// Use the CUDA execution provider when the library has it.
    pub cuda: bool,
    /// Intra-op threads of the CPU provider (0 = ONNX Runtime's default).
    pub threads: usize,
}

impl Default for OnnxConfig {
    fn default() -> Self {
        Self {
            ort_lib: None,
            adapter: Adapter::Auto,
            pad_multiple: 32,
            fixed_size: FixedSize::Auto,
            cuda: true,
            threads: 0,
        }
    }
}

const INSTALL_HINT: &str = "pass --ort-lib PATH (a libonnxruntime.so), set ORT_DYLIB_PATH, or install the \
     Python wheel (`pip install onnxruntime`, or `onnxruntime-gpu` for CUDA)";

/// Finds the ONNX Runtime library: `explicit`, then `ORT_DYLIB_PATH`, then the `onnxruntime` Python wheel.
pub fn find_ort_library(explicit: Option<&Path>) -> Result<PathBuf, StereoError> {
    if let Some(p) = explicit {
        return if p.is_file() {
            Ok(p.to_path_buf())
        } else {
            Err(StereoError::Onnx(format!("library {} does not exist; {INSTALL_HINT}", p.display())))
        };
    }
    if let Some(p) = std::env::var_os("ORT_DYLIB_PATH") {
        let p = PathBuf::from(p);
        return if p.is_file() {
            Ok(p)
        } else {
            Err(StereoError::Onnx(format!("ORT_DYLIB_PATH={} does not exist; {INSTALL_HINT}", p.display())))
        };
    }
    let out = std::process::Command::new("python3")
        .args(["-c", "import onnxruntime, os; print(os.path.dirname(onnxruntime.__file__))"])
        .output();
    if let Ok(out) = out
        && out.status.success()
    {
        let dir = PathBuf::from(String::from_utf8_lossy(&out.stdout).trim()).join("capi");
        if let Ok(rd) = std::fs::read_dir(&dir) {
            let mut libs: Vec<PathBuf> = rd
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| p.file_name().and_then(|n| n.to_str()).is_some_and(|n| n.starts_with("libonnxruntime.so")))
                .collect();
            libs.sort();
            if let Some(p) = libs.pop() {
                return Ok(p);
            }
        }
    }
    Err(StereoError::Onnx(format!("no ONNX Runtime library found; {INSTALL_HINT}")))
}

static ENV: Mutex<Option<(ort::environment::Environment, PathBuf)>> = Mutex::new(None);

/// Loads ONNX Runtime once per process (the first library loaded wins; later calls reuse it; a failed load is
/// not remembered, so a later call with a good library succeeds).
fn environment(explicit: Option<&Path>) -> Result<ort::environment::Environment, StereoError> {
    let lib = find_ort_library(explicit)?;
    let mut slot = ENV.lock().unwrap_or_else(|e| e.into_inner());
    if let Some((env, first)) = slot.as_ref() {
        if *first != lib {
            tracing::warn!(
                "ONNX Runtime already loaded from {}; ignoring {} (one library per process)",
                first.display(),
                lib.display()
            );
        }
        return Ok(env.clone());
    }
    let env = ort::init_from(&lib)
        .map_err(|e| StereoError::Onnx(format!("cannot load {}: {e}; {INSTALL_HINT}", lib.display())))?
        .with_name("nevstereo")
        .build()
        .map_err(|e| StereoError::Onnx(format!("cannot create the environment from {}: {e}", lib.display())))?;
    *slot = Some((env.clone(), lib));
    Ok(env)
}

/// Input geometry of one run.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Plan {
    /// Replicate padding to (`height`, `width`) with `top` rows above and `left` columns on the left.
    Pad { height: usize, width: usize, top: usize, left: usize },
    /// Bilinear resize to (`height`, `width`).
    Resize { height: usize, width: usize },
}

/// FoundationStereo's `InputPadder`: pad to a multiple of `m`, the extra split evenly (the odd one after).
pub fn pad_plan(h: usize, w: usize, m: usize) -> Plan {
    let m = m.max(1);
    let (ph, pw) = (h.div_ceil(m) * m, w.div_ceil(m) * m);
    Plan::Pad { height: ph, width: pw, top: (ph - h) / 2, left: (pw - w) / 2 }
}

/// The plan for a model exported at (`mh`, `mw`).
pub fn fixed_plan(h: usize, w: usize, mh: usize, mw: usize, mode: FixedSize) -> Result<Plan, StereoError> {
    let fits = h <= mh && w <= mw;
    match mode {
        FixedSize::Resize => Ok(Plan::Resize { height: mh, width: mw }),
        FixedSize::Pad if !fits => Err(StereoError::Onnx(format!(
            "the pair ({w}x{h}) is larger than the model's fixed input size {mw}x{mh}; use resizing"
        ))),
        _ if fits => Ok(Plan::Pad { height: mh, width: mw, top: (mh - h) / 2, left: (mw - w) / 2 }),
        _ => Ok(Plan::Resize { height: mh, width: mw }),
    }
}

/// Planar RGB 0..255 (3, h, w) of an image in [0, 1] (grey replicated to 3 channels).
fn planar_255(im: &Image<f32>) -> Vec<f32> {
    let (n, c) = (im.num_pixels(), im.channels as usize);
    let mut out = vec![0f32; 3 * n];
    for i in 0..n {
        for k in 0..3 {
            out[k * n + i] = im.data[i * c + if c == 3 { k } else { 0 }] * 255.0;
        }
    }
    out
}

/// Replicate-pads each plane of `src` (planes of h x w) to `ph` x `pw` with `top` rows above and `left` columns
/// on the left (`pad = (ph, pw, top, left)`).
fn pad_planes(src: &[f32], planes: usize, h: usize, w: usize, pad: (usize, usize, usize, usize)) -> Vec<f32> {
    let (ph, pw, top, left) = pad;
    let mut out = vec![0f32; planes * ph * pw];
    for p in 0..planes {
        for y in 0..ph {
            let sy = (y as isize - top as isize).clamp(0, h as isize - 1) as usize;
            for x in 0..pw {
                let sx = (x as isize - left as isize).clamp(0, w as isize - 1) as usize;
                out[(p * ph + y) * pw + x] = src[(p * h + sy) * w + sx];
            }
        }
    }
    out
}

/// Bilinear resize of each plane (pixel centres aligned, borders clamped).
fn resize_planes(src: &[f32], planes: usize, h: usize, w: usize, oh: usize, ow: usize) -> Vec<f32> {
    let mut out = vec![0f32; planes * oh * ow];
    let (sy, sx) = (h as f64 / oh as f64, w as f64 / ow as f64);
    for p in 0..planes {
        let s = &src[p * h * w..(p + 1) * h * w];
        for y in 0..oh {
            let fy = ((y as f64 + 0.5) * sy - 0.5).clamp(0.0, (h - 1) as f64);
            let (y0, ty) = (fy.floor() as usize, (fy - fy.floor()) as f32);
            let y1 = (y0 + 1).min(h - 1);
            for x in 0..ow {
                let fx = ((x as f64 + 0.5) * sx - 0.5).clamp(0.0, (w - 1) as f64);
                let (x0, tx) = (fx.floor() as usize, (fx - fx.floor()) as f32);
                let x1 = (x0 + 1).min(w - 1);
                let a = s[y0 * w + x0] * (1.0 - tx) + s[y0 * w + x1] * tx;
                let b = s[y1 * w + x0] * (1.0 - tx) + s[y1 * w + x1] * tx;
                out[(p * oh + y) * ow + x] = a * (1.0 - ty) + b * ty;
            }
        }
    }
    out
}

/// A stereo model run through ONNX Runtime.
pub struct OnnxMatcher {
    session: Mutex<Session>,
    config: OnnxConfig,
    model: PathBuf,
    left_name: String,
    right_name: String,
    output_name: String,
    adapter: Adapter,
    fp16: bool,
    /// Fixed input size (H, W), if the model has one.
    fixed: Option<(usize, usize)>,
    provider: String,
}

impl std::fmt::Debug for OnnxMatcher {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("OnnxMatcher")
            .field("model", &self.model)
            .field("adapter", &self.adapter)
            .field("fp16", &self.fp16)
            .field("fixed", &self.fixed)
            .field("provider", &self.provider)
            .finish()
    }
}

fn tensor_info(t: &ValueType) -> Option<(TensorElementType, Vec<i64>)> {
    match t {
        ValueType::Tensor { ty, shape, .. } => Some((*ty, shape.iter().copied().collect())),
        _ => None,
    }
}

impl OnnxMatcher {
    /// Loads ONNX Runtime and the model, and detects its contract (names, fixed size, precision).
    pub fn new(model: &Path, config: OnnxConfig) -> Result<Self, StereoError> {
        if !model.is_file() {
            return Err(StereoError::Onnx(format!(
                "model file {} not found (pass --model M.onnx, e.g. a FoundationStereo export made with \
                 scripts/make_onnx.py)",
                model.display()
            )));
        }
        let env = environment(config.ort_lib.as_deref())?;
        let mut builder = Session::builder(&env).map_err(|e| StereoError::Onnx(format!("session builder: {e}")))?;
        builder = builder
            .with_optimization_level(GraphOptimizationLevel::All)
            .map_err(|e| StereoError::Onnx(format!("optimisation level: {e}")))?;
        if config.threads > 0 {
            builder = builder
                .with_intra_threads(config.threads)
                .map_err(|e| StereoError::Onnx(format!("intra-op threads: {e}")))?;
        }
        let mut provider = "CPUExecutionProvider".to_string();
        if config.cuda {
            use ort::ep::ExecutionProvider;
            let cuda = ort::ep::CUDA::default();
            match ort::ep::CUDA::is_available() {
                Ok(true) => {
                    builder = builder
                        .with_execution_providers([cuda.build().error_on_failure()])
                        .map_err(|e| StereoError::Onnx(format!("CUDA execution provider: {e}")))?;
                    provider = "CUDAExecutionProvider".into();
                }
                _ => tracing::info!("the CUDA execution provider is not in this ONNX Runtime; running on the CPU"),
            }
        }
        let session = builder
            .commit_from_file(model)
            .map_err(|e| StereoError::Onnx(format!("cannot load model {}: {e}", model.display())))?;
        let inputs: Vec<(String, ValueType)> =
            session.inputs().iter().map(|o| (o.name().to_string(), o.dtype().clone())).collect();
        let outputs: Vec<(String, ValueType)> =
            session.outputs().iter().map(|o| (o.name().to_string(), o.dtype().clone())).collect();
        let bad = |msg: String| StereoError::Onnx(format!("model {}: {msg}", model.display()));
        if inputs.len() != 2 {
            return Err(bad(format!(
                "{} inputs ({}); a stereo model needs exactly two (left, right)",
                inputs.len(),
                inputs.iter().map(|i| i.0.as_str()).collect::<Vec<_>>().join(", ")
            )));
        }
        if outputs.is_empty() {
            return Err(bad("no outputs".into()));
        }
        let named = inputs.iter().any(|i| i.0 == "left")
            && inputs.iter().any(|i| i.0 == "right")
            && outputs.iter().any(|o| o.0 == "disp");
        let adapter = match config.adapter {
            Adapter::Auto if named => Adapter::FoundationStereo,
            Adapter::Auto => Adapter::CreStereo,
            a => a,
        };
        let (left_name, right_name, output_name) = if adapter == Adapter::FoundationStereo {
            if !named {
                return Err(bad("the FoundationStereo contract needs inputs 'left', 'right' and output 'disp'".into()));
            }
            ("left".to_string(), "right".to_string(), "disp".to_string())
        } else {
            (inputs[0].0.clone(), inputs[1].0.clone(), outputs[0].0.clone())
        };
        let (ity, ishape) = tensor_info(&inputs[0].1).ok_or_else(|| bad("input 0 is not a tensor".into()))?;
        let (oty, _) = tensor_info(
            &outputs.iter().find(|o| o.0 == output_name).map(|o| o.1.clone()).unwrap_or(outputs[0].1.clone()),
        )
        .ok_or_else(|| bad("the output is not a tensor".into()))?;
        let fp16 = match ity {
            TensorElementType::Float32 => false,
            TensorElementType::Float16 => true,
            t => return Err(bad(format!("input element type {t:?}; need float32 or float16"))),
        };
        if !matches!(oty, TensorElementType::Float32 | TensorElementType::Float16) {
            return Err(bad(format!("output element type {oty:?}; need float32 or float16")));
        }
        if ishape.len() != 4 || (ishape[1] > 0 && ishape[1] != 3) {
            return Err(bad(format!("input shape {ishape:?}; need (1, 3, H, W)")));
        }
        let fixed = (ishape[2] > 0 && ishape[3] > 0).then(|| (ishape[2] as usize, ishape[3] as usize));
        tracing::info!(
            model = %model.display(), adapter = ?adapter, fp16, fixed = ?fixed, provider = %provider,
            "ONNX stereo model loaded"
        );
        Ok(Self {
            session: Mutex::new(session),
            config,
            model: model.to_path_buf(),
            left_name,
            right_name,
            output_name,
            adapter,
            fp16,
            fixed,
            provider,
        })
    }

    /// The execution provider the session was created with.
    pub fn provider(&self) -> &str {
        &self.provider
    }

    /// The adapter in use (after auto-detection).
    pub fn adapter(&self) -> Adapter {
        self.adapter
    }

    /// The model's fixed input size (H, W), if any.
    pub fn fixed_size(&self) -> Option<(usize, usize)> {
        self.fixed
    }

    /// True for a float16 model.
    pub fn is_fp16(&self) -> bool {
        self.fp16
    }

    /// The input plan for a pair of `h` x `w`.
    pub fn plan(&self, h: usize, w: usize) -> Result<Plan, StereoError> {
        match self.fixed {
            Some((mh, mw)) => fixed_plan(h, w, mh, mw, self.config.fixed_size),
            None => Ok(pad_plan(h, w, self.config.pad_multiple as usize)),
        }
    }

    /// Runs the model on planar (3, h, w) inputs, returning the (h, w) disparity plane of channel 0.
    fn run(&self, l: &[f32], r: &[f32], h: usize, w: usize) -> Result<Vec<f32>, StereoError> {
        let err = |e: ort::Error| StereoError::Onnx(format!("running {}: {e}", self.model.display()));
        let shape = [1usize, 3, h, w];
        let mut session = self.session.lock().unwrap_or_else(|e| e.into_inner());
        let outputs = if self.fp16 {
            let lh: Vec<f16> = l.iter().map(|&v| f16::from_f32(v)).collect();
            let rh: Vec<f16> = r.iter().map(|&v| f16::from_f32(v)).collect();
            session.run(ort::inputs![
                self.left_name.as_str() => TensorRef::from_array_view((shape, &*lh)).map_err(err)?,
                self.right_name.as_str() => TensorRef::from_array_view((shape, &*rh)).map_err(err)?,
            ])
        } else {
            session.run(ort::inputs![
                self.left_name.as_str() => TensorRef::from_array_view((shape, l)).map_err(err)?,
                self.right_name.as_str() => TensorRef::from_array_view((shape, r)).map_err(err)?,
            ])
        }
        .map_err(err)?;
        let out = outputs
            .get(&self.output_name)
            .ok_or_else(|| StereoError::Onnx(format!("the model has no output '{}'", self.output_name)))?;
        let (oshape, data): (Vec<i64>, Vec<f32>) = match out.try_extract_tensor::<f32>() {
            Ok((s, d)) => (s.to_vec(), d.to_vec()),
            Err(_) => {
                let (s, d) = out.try_extract_tensor::<f16>().map_err(err)?;
                (s.to_vec(), d.iter().map(|v| v.to_f32()).collect())
            }
        };
        let (oh, ow) = match oshape.as_slice() {
            [_, _, a, b] | [_, a, b] => (*a as usize, *b as usize),
            [a, b] => (*a as usize, *b as usize),
            s => return Err(StereoError::Onnx(format!("output shape {s:?}; need (1, C, H, W)"))),
        };
        if (oh, ow) != (h, w) {
            return Err(StereoError::Onnx(format!("output is {ow}x{oh}, the input was {w}x{h}; need full resolution")));
        }
        let mut plane = data[..h * w].to_vec();
        if self.adapter == Adapter::RaftStereo {
            plane.iter_mut().for_each(|v| *v = -*v);
        }
        Ok(plane)
    }
}

impl Matcher for OnnxMatcher {
    fn name(&self) -> String {
        format!("onnx:{}", self.model.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default())
    }

    /// Learned models search their own disparity range; `max_disp` is only checked. Pixels whose disparity is
    /// not finite, not positive or points outside the right image (`x - d < 0`) are invalid; nothing is filled.
    fn compute(&self, left: &Image<f32>, right: &Image<f32>, max_disp: u32) -> Result<Disparity, StereoError> {
        check_pair(left, right, max_disp)?;
        let (w, h) = (left.width as usize, left.height as usize);
        let (l, r) = (planar_255(left), planar_255(right));
        let disp: Vec<f32> = match self.plan(h, w)? {
            Plan::Pad { height, width, top, left: lft } => {
                let lp = pad_planes(&l, 3, h, w, (height, width, top, lft));
                let rp = pad_planes(&r, 3, h, w, (height, width, top, lft));
                let out = self.run(&lp, &rp, height, width)?;
                let mut d = vec![0f32; w * h];
                for y in 0..h {
                    d[y * w..(y + 1) * w].copy_from_slice(&out[(y + top) * width + lft..(y + top) * width + lft + w]);
                }
                d
            }
            Plan::Resize { height, width } => {
                let lr = resize_planes(&l, 3, h, w, height, width);
                let rr = resize_planes(&r, 3, h, w, height, width);
                let out = self.run(&lr, &rr, height, width)?;
                let scale = w as f32 / width as f32;
                resize_planes(&out, 1, height, width, h, w).into_iter().map(|v| v * scale).collect()
            }
        };
        let mut res = Disparity::invalid(w as u32, h as u32);
        for (i, &d) in disp.iter().enumerate() {
            let x = (i % w) as f32;
            if d.is_finite() && d > 0.0 && x - d >= 0.0 {
                res.disp.data[i] = d;
                res.state.data[i] = PixelState::Valid as u8;
            }
        }
        Ok(res)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn padding_is_split_evenly_to_a_multiple_of_32() {
        // FoundationStereo's InputPadder on motorcycle (741x500): 27 columns (13 left, 14 right), 12 rows (6, 6)
        assert_eq!(pad_plan(500, 741, 32), Plan::Pad { height: 512, width: 768, top: 6, left: 13 });
        assert_eq!(pad_plan(64, 96, 32), Plan::Pad { height: 64, width: 96, top: 0, left: 0 });
    }

    #[test]
    fn fixed_size_plans() {
        assert_eq!(
            fixed_plan(50, 70, 64, 96, FixedSize::Auto).unwrap(),
            Plan::Pad { height: 64, width: 96, top: 7, left: 13 }
        );
        assert_eq!(fixed_plan(128, 192, 64, 96, FixedSize::Auto).unwrap(), Plan::Resize { height: 64, width: 96 });
        assert!(fixed_plan(128, 192, 64, 96, FixedSize::Pad).unwrap_err().to_string().contains("larger"));
    }

    #[test]
    fn replicate_padding_and_linear_resize() {
        let src = vec![1.0, 2.0, 3.0, 4.0]; // 2x2
        let p = pad_planes(&src, 1, 2, 2, (4, 4, 1, 1));
        assert_eq!(&p[..4], &[1.0, 1.0, 2.0, 2.0]);
        assert_eq!(&p[12..], &[3.0, 3.0, 4.0, 4.0]);
        // a linear ramp survives down- and up-sampling in the interior
        let ramp: Vec<f32> = (0..8 * 8).map(|i| (i % 8) as f32).collect();
        let down = resize_planes(&ramp, 1, 8, 8, 4, 4);
        assert!((down[1] - 2.5).abs() < 1e-6, "{down:?}");
    }

    #[test]
    fn missing_library_and_model_have_clear_messages() {
        let e = find_ort_library(Some(Path::new("/nonexistent/libonnxruntime.so"))).unwrap_err().to_string();
        assert!(e.contains("/nonexistent/libonnxruntime.so") && e.contains("--ort-lib") && e.contains("pip install"));
        let e = OnnxMatcher::new(Path::new("/nonexistent/model.onnx"), OnnxConfig::default()).unwrap_err().to_string();
        assert!(e.contains("model file /nonexistent/model.onnx not found") && e.contains("--model"), "{e}");
    }
}
