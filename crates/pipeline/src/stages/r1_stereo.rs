//! Stage 2b, R1 stereo: the matcher (`[matcher]`) on every R1 pair, disparity turned into depth in the
//! view's camera; with several virtual views per camera, each pair matched and their depths fused
//! (`[matcher.fuse]`, `nevstereo_stereo::multi::fuse_depths`).

use super::context::write_depth_set;
use super::r1_pairs::{PairInfo, right_file};
use super::{Outcome, StageDef, json};
use crate::config::{MatcherConfig, MatcherKind};
use anyhow::{Context, Result, bail};
use nevstereo_geom::DepthMap;
use nevstereo_io::Scene;
use nevstereo_io::image_io;
use nevstereo_stereo::{Matcher, Sgm};
use std::path::Path;

pub const STAGE: StageDef = StageDef {
    name: "r1_stereo",
    inputs: &["r1_pairs"],
    config: |c| json(&c.matcher),
    body: |cx, dir, notes| {
        match_pairs(cx.scene()?, cx.dir("r1_pairs")?, &cx.cfg.matcher, dir, notes)?;
        Ok(Outcome::Done)
    },
};

/// The configured matcher (`ort_lib`: the ONNX Runtime library, default `ORT_DYLIB_PATH`, then the
/// onnxruntime Python wheel).
pub fn matcher(cfg: &MatcherConfig, ort_lib: Option<std::path::PathBuf>) -> Result<Box<dyn Matcher>> {
    Ok(match cfg.kind {
        MatcherKind::Sgm => Box::new(Sgm::new(cfg.sgm.clone())),
        MatcherKind::Onnx => {
            let m = cfg.model.as_ref().context(
                "matcher.kind = \"onnx\" needs matcher.model = \"path/to/model.onnx\" (for example an exported FoundationStereo)",
            )?;
            let onnx = nevstereo_stereo::OnnxConfig { ort_lib, ..Default::default() };
            Box::new(nevstereo_stereo::OnnxMatcher::new(m, onnx)?)
        }
    })
}

/// Matches the pair of every frame of `scene` in `pairs_dir` and writes `dir/<stem>.exr` (and previews).
pub fn match_pairs(
    scene: &Scene,
    pairs_dir: &Path,
    cfg: &MatcherConfig,
    dir: &Path,
    notes: &mut Vec<String>,
) -> Result<()> {
    let infos: Vec<PairInfo> = serde_json::from_slice(&std::fs::read(pairs_dir.join("pairs.json"))?)?;
    let matcher = matcher(cfg, None)?;
    let mut valid = 0usize;
    let mut total = 0usize;
    let mut border = 0usize;
    let mut pairs = 0usize;
    for (i, f) in scene.frames.iter().enumerate() {
        crate::interrupt::check()?;
        let info = infos.iter().find(|p| p.name == f.name).with_context(|| format!("no stereo pair for {}", f.name))?;
        let stem = f.stem();
        let left = image_io::read_rgb(&pairs_dir.join(format!("{stem}_left.png")))?;
        // the renderer's depth of the left view says which matches fall outside the right image
        let fd = pairs_dir.join("field_depth").join(format!("{stem}.exr"));
        let field_depth = image_io::read_depth_sized(&fd, None, info.view_camera.width, info.view_camera.height)
            .with_context(|| format!("reading {}", fd.display()))?;
        let left_view = info.rotation.to_view(&left, info.view_camera.width, info.view_camera.height);
        let mut depths = vec![];
        for k in 0..=info.extra.len() {
            let g = info.geometry(k);
            let right = image_io::read_rgb(&pairs_dir.join(right_file(&stem, k)))?;
            let l = if k == 0 { left.clone() } else { g.rotation.from_view(&left_view) };
            let (d, _, b) = nevstereo_stereo::multi::match_pair(
                matcher.as_ref(),
                &l,
                &right,
                &g.rotation.from_view(&field_depth),
                &g,
                cfg.use_filled,
            )
            .with_context(|| format!("matching pair {k} of {}", f.name))?;
            border += b;
            depths.push((d, g.camera.fx * g.baseline));
        }
        let est: Vec<_> = depths.iter().map(|(d, fb)| (d, *fb)).collect();
        let depth = nevstereo_stereo::fuse_depths(&est, &cfg.fuse)?;
        pairs += depths.len();
        let c = scene.pinhole(i);
        if depth.width != c.width || depth.height != c.height {
            bail!("{}: stereo depth is {}x{}, the camera {}x{}", f.name, depth.width, depth.height, c.width, c.height);
        }
        valid += depth.data.iter().filter(|&&d| DepthMap::valid_depth(d)).count();
        total += depth.data.len();
        write_depth_set(dir, &stem, &depth, true)?;
    }
    notes.push(format!(
        "matcher {} on {pairs} pairs, {:.1}% of pixels with depth ({:.1}% of the pairs' pixels dropped: their \
         match lies outside the right image)",
        matcher.name(),
        100.0 * valid as f64 / total.max(1) as f64,
        100.0 * border as f64 / (total * pairs / scene.frames.len().max(1)).max(1) as f64
    ));
    Ok(())
}
