//! `nevstereo fuse`: TSDF fusion of per-view depth maps into a mesh, a point cloud and ray-cast depths.

use anyhow::{Context, Result, bail};
use nevstereo_fusion::{DepthFrame, RaycastConfig, TsdfVolume, extract_mesh};
use nevstereo_geom::{DepthMap, Image, Pinhole, Pose};
use nevstereo_io::image_io;
use serde_json::json;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Arguments of `fuse`.
#[derive(clap::Args)]
pub struct FuseArgs {
    /// The data set (any format `read_scene` detects) with poses.
    data: PathBuf,
    /// Folder of depth maps named by image stem (`.exr`, `.pfm`, `.npy`, 16-bit `.png` in mm), or `gt` for the
    /// data set's ground-truth depth.
    #[arg(long)]
    depth: String,
    /// Output folder: mesh.ply, points.ply (the depth pixels, one averaged point per voxel, with normals),
    /// raycast/<stem>.pfm and .png.
    #[arg(long)]
    out: PathBuf,
    /// Voxel size in metres.
    #[arg(long)]
    voxel: Option<f64>,
    /// Truncation distance: a number of voxels (`3`, or `3vox`, as `[mesh.tsdf] trunc_voxels`) or metres with
    /// `m` (`0.04m`, as Open3D's `sdf_trunc`).
    #[arg(long, value_parser = parse_trunc, value_name = "N|Nvox|Xm")]
    trunc: Option<Trunc>,
    /// Depths beyond this (metres) are ignored.
    #[arg(long)]
    max_depth: Option<f64>,
    /// Remove connected mesh fragments with fewer faces than this (a shorthand for
    /// `--set mesh.mesh.min_fragment_faces=N`).
    #[arg(long)]
    min_fragment_faces: Option<usize>,
    /// Memory limit of the volume in GiB.
    #[arg(long)]
    memory_gib: Option<f64>,
    /// Skip writing the ray-cast depth maps.
    #[arg(long)]
    no_raycast: bool,
    /// Print one JSON object on the last line.
    #[arg(long)]
    json: bool,
    /// The configuration: `fuse` reads `[mesh]` (its `tsdf` and `mesh` tables; the flags above override them).
    #[command(flatten)]
    cfg: crate::config_args::ConfigArgs,
}

/// A posed view with its depth and optional colour.
pub struct View {
    pub stem: String,
    pub cam: Pinhole,
    pub pose: Pose,
    pub depth: DepthMap,
    pub color: Option<Image<f32>>,
}

/// Loads the posed frames of a data set with depth from `depth` (`gt` or a folder).
pub fn load_views(data: &Path, depth: &str, with_color: bool) -> Result<Vec<View>> {
    let scene = nevstereo_io::read_scene(data).with_context(|| format!("reading the data set {}", data.display()))?;
    let mut views = Vec::new();
    let mut no_pose = 0;
    for (i, f) in scene.frames.iter().enumerate() {
        let Some(pose) = f.pose else {
            no_pose += 1;
            continue;
        };
        let stem = f.stem();
        let cam = scene.pinhole(i);
        let d = if depth == "gt" {
            match nevstereo_io::load_depth_gt(&scene, i).with_context(|| format!("GT depth of frame {}", f.name))? {
                Some(d) => d,
                None => bail!("frame {} of {} has no GT depth (--depth gt)", f.name, data.display()),
            }
        } else {
            let dir = Path::new(depth);
            let Some(p) = image_io::find_depth(dir, &stem) else {
                tracing::warn!("no depth map for frame {} in {}; frame skipped", f.name, dir.display());
                continue;
            };
            image_io::read_depth(&p, None).with_context(|| format!("reading depth {}", p.display()))?
        };
        if d.width != cam.width || d.height != cam.height {
            bail!(
                "depth map of frame {} is {}x{} but its camera is {}x{}",
                f.name,
                d.width,
                d.height,
                cam.width,
                cam.height
            );
        }
        let color = if with_color && f.image.is_file() {
            match image_io::read_rgb(&f.image) {
                Ok(c) if c.width == d.width && c.height == d.height => Some(c),
                Ok(c) => {
                    tracing::warn!(
                        "image {} is {}x{}, depth {}x{}: fused without colour",
                        f.image.display(),
                        c.width,
                        c.height,
                        d.width,
                        d.height
                    );
                    None
                }
                Err(e) => {
                    tracing::warn!("{e}: frame fused without colour");
                    None
                }
            }
        } else {
            None
        };
        views.push(View { stem, cam, pose, depth: d, color });
    }
    if no_pose > 0 {
        tracing::warn!("{no_pose} frames without a pose skipped");
    }
    if views.is_empty() {
        bail!("{}: no frame has both a pose and a depth map", data.display());
    }
    Ok(views)
}

/// Writes a depth map as PFM (invalid = inf) and 16-bit PNG in mm.
pub fn write_depth_pair(dir: &Path, stem: &str, d: &DepthMap) -> Result<()> {
    let mut pfm = d.clone();
    for v in &mut pfm.data {
        if !DepthMap::valid_depth(*v) {
            *v = f32::INFINITY;
        }
    }
    image_io::write_pfm(&dir.join(format!("{stem}.pfm")), &pfm)?;
    image_io::write_depth_png16(&dir.join(format!("{stem}.png")), d)?;
    Ok(())
}

/// `--trunc`: voxels or metres.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Trunc {
    Voxels(f64),
    Metres(f64),
}

/// Parses `--trunc`: `3` or `3vox` (voxels), `0.04m` (metres); positive and finite.
pub fn parse_trunc(s: &str) -> Result<Trunc, String> {
    let t = s.trim();
    let (num, metres) = if let Some(n) = t.strip_suffix("vox") {
        (n, false)
    } else if let Some(n) = t.strip_suffix('m') {
        (n, true)
    } else {
        (t, false)
    };
    let v: f64 =
        num.trim().parse().map_err(|_| format!("'{s}' is not N (voxels), Nvox or Xm (metres), e.g. 3 or 0.04m"))?;
    if !(v.is_finite() && v > 0.0) {
        return Err(format!("'{s}': the truncation must be positive"));
    }
    Ok(if metres { Trunc::Metres(v) } else { Trunc::Voxels(v) })
}

/// Runs `fuse`.
pub fn run(a: FuseArgs, quiet: bool) -> Result<()> {
    let views = load_views(&a.data, &a.depth, true)?;
    let extra: Vec<String> = a.min_fragment_faces.iter().map(|n| format!("mesh.mesh.min_fragment_faces={n}")).collect();
    let stage = a.cfg.resolve_with(None, &extra)?.config.mesh;
    let mut cfg = stage.tsdf.clone();
    if let Some(v) = a.voxel {
        cfg.voxel_size = v;
    }
    match a.trunc {
        Some(Trunc::Voxels(t)) => cfg.trunc_voxels = t,
        Some(Trunc::Metres(m)) => {
            cfg.trunc_voxels = m / cfg.voxel_size;
            tracing::info!("--trunc {m} m = {:.3} voxels of {} m", cfg.trunc_voxels, cfg.voxel_size);
        }
        None => {}
    }
    if let Some(m) = a.max_depth {
        cfg.max_depth = m;
    }
    if let Some(g) = a.memory_gib {
        cfg.memory_limit_bytes = (g * (1u64 << 30) as f64) as u64;
    }
    let mut vol = TsdfVolume::new(cfg.clone())?;
    let frames: Vec<DepthFrame> = views
        .iter()
        .map(|v| DepthFrame { cam: &v.cam, pose: &v.pose, depth: &v.depth, color: v.color.as_ref() })
        .collect();
    let est = vol.check_memory(&frames).context("memory check of the TSDF volume")?;
    tracing::info!(
        "{} views, voxel {} m: {} blocks, {:.1} MiB expected",
        views.len(),
        cfg.voxel_size,
        est.blocks,
        est.bytes as f64 / (1u64 << 20) as f64
    );
    let bar = if quiet { indicatif::ProgressBar::hidden() } else { indicatif::ProgressBar::new(frames.len() as u64) };
    let t = Instant::now();
    for (f, v) in frames.iter().zip(&views) {
        let st = vol.integrate(f).with_context(|| format!("integrating frame {}", v.stem))?;
        if st.invalid_pixels > 0 {
            tracing::debug!("frame {}: {} invalid depth pixels skipped", v.stem, st.invalid_pixels);
        }
        bar.inc(1);
    }
    bar.finish_and_clear();
    let t_int = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let mesh = extract_mesh(&vol, &stage.mesh);
    let t_mesh = t.elapsed().as_secs_f64();
    if mesh.faces.is_empty() {
        bail!(
            "the fused mesh is empty (0 faces at voxel {} m): {}; nothing written (check --voxel, --max-depth, the \
             depth maps and the poses)",
            cfg.voxel_size,
            nevstereo_fusion::empty_mesh_reason(&vol, &stage.mesh, &frames)
        );
    }
    nevstereo_io::ply::write_mesh(&a.out.join("mesh.ply"), &mesh, true)?;
    // the depth pixels back-projected, one averaged point per voxel, as the run's points.ply
    let (pc, ps) = nevstereo_fusion::depth_points(&frames, cfg.voxel_size, 0.05);
    tracing::info!("points.ply: {} depth pixels in {} voxels", ps.pixels, ps.points);
    nevstereo_io::ply::write_points(&a.out.join("points.ply"), &pc, true)?;
    let mut raycast_valid = 0u64;
    if !a.no_raycast {
        let dir = a.out.join("raycast");
        for v in &views {
            let r = vol.raycast(&v.cam, &v.pose, &RaycastConfig { normals: false, ..Default::default() });
            raycast_valid += r.valid_pixels;
            write_depth_pair(&dir, &v.stem, &r.depth)?;
        }
    }
    let st = vol.stats();
    let out = json!({
        "command": "fuse", "views": views.len(), "voxel_m": cfg.voxel_size, "trunc_voxels": cfg.trunc_voxels,
        "max_depth_m": cfg.max_depth, "blocks": vol.num_blocks(), "volume_bytes": vol.memory_bytes(),
        "valid_pixels": st.valid_pixels, "invalid_pixels": st.invalid_pixels, "out_of_range_pixels": st.out_of_range_pixels,
        "vertices": mesh.vertices.len(), "triangles": mesh.faces.len(), "raycast_valid_pixels": raycast_valid,
        "integrate_s": t_int, "mesh_s": t_mesh, "out": a.out,
    });
    if !a.json {
        println!(
            "fused {} views into {} blocks ({:.1} MiB): mesh {} vertices / {} triangles -> {}",
            views.len(),
            vol.num_blocks(),
            vol.memory_bytes() as f64 / (1u64 << 20) as f64,
            mesh.vertices.len(),
            mesh.faces.len(),
            a.out.join("mesh.ply").display()
        );
    }
    println!("{out}");
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn trunc_is_voxels_unless_it_ends_in_m() {
        assert_eq!(parse_trunc("3"), Ok(Trunc::Voxels(3.0)));
        assert_eq!(parse_trunc("2.5vox"), Ok(Trunc::Voxels(2.5)));
        assert_eq!(parse_trunc("0.04m"), Ok(Trunc::Metres(0.04)));
        assert_eq!(parse_trunc(" 0.04 m"), Ok(Trunc::Metres(0.04)));
        assert!(parse_trunc("3cm").unwrap_err().contains("'3cm' is not N (voxels)"));
        assert!(parse_trunc("0m").unwrap_err().contains("must be positive"));
    }
}
