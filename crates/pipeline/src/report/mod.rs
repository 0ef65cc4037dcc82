//! The run report: `report.json` (machine-readable) and `report.html`, a page that opens from disk with no server
//! and no network: the demo's claims, a WebGL2 view of the mesh, the points and the cameras (`viewer.rs`,
//! `viewer.js`), the metrics stage by stage (`tables.rs`), SVG plots (`plots.rs`) and the per-view pictures
//! (`pictures.rs`), whose PNG previews the writer puts into `report_files/` beside the page.

mod colour;
mod html;
mod orbit;
mod pictures;
mod plots;
mod run_folder;
mod tables;
mod viewer;

use crate::stage::StageRecord;
use serde::{Deserialize, Serialize};
use std::path::Path;

pub use orbit::write_orbit_gif;
pub use viewer::{VIEWER_JS, ViewerLimits};

/// The report's 3D view data (the JSON `viewer.js` reads) of a posed scene, with the refined poses, a mesh and
/// points (PLY files) when given, and no per-view pictures; `nevstereo view` serves it.
pub fn scene_view_data(
    scene: &nevstereo_io::Scene,
    refined: Option<&nevstereo_io::Scene>,
    mesh: Option<&Path>,
    points: Option<&Path>,
    limits: &ViewerLimits,
) -> anyhow::Result<serde_json::Value> {
    viewer::scene_data(scene, refined, mesh, points, &[], limits)
}

/// Folder of the report's previews, beside `report.html` (rewritten by every [`Report::write`]).
pub const REPORT_FILES: &str = "report_files";

/// One of the demo's claims, checked on its run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Claim {
    pub claim: String,
    pub measured: String,
    pub holds: bool,
}

/// The contents of `report.json`.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct Report {
    pub nevstereo_version: String,
    pub input: String,
    pub preset: String,
    /// Stages in pipeline order.
    pub stages: Vec<StageRecord>,
    /// Metrics by product (`coarse_depth`, `r1_stereo_depth`, `mvcg_depth`, `final_depth`, `input_poses`,
    /// `refined_poses`, `coarse_nvs`, `refined_nvs`, `mesh`) when ground truth is given.
    pub metrics: serde_json::Map<String, serde_json::Value>,
    /// Figures, as paths relative to the output folder, with captions.
    pub figures: Vec<(String, String)>,
    /// Warnings and fallbacks the stages reported.
    pub warnings: Vec<String>,
    pub total_seconds: f64,
    /// The ground-truth data set the run was evaluated against (its GT depth and images are shown).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gt: Option<String>,
    /// The demo's claims (shown at the top of its report).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub claims: Vec<Claim>,
}

impl Report {
    /// The per-stage timing table (like the paper's Table 8), as text.
    pub fn timing_table(&self) -> String {
        let mut s = format!("{:<16} {:>10}  {}\n", "stage", "seconds", "");
        for st in &self.stages {
            s.push_str(&format!(
                "{:<16} {:>10.1}  {}\n",
                st.name,
                st.seconds,
                match (st.not_needed, st.skipped, &st.rerun_reason) {
                    (true, _, _) => "(not needed)".to_string(),
                    (false, true, _) => "(reused)".to_string(),
                    (false, false, Some(why)) => format!("(re-run: {why})"),
                    _ => String::new(),
                }
            ));
        }
        s.push_str(&format!("{:<16} {:>10.1}\n", "total", self.stages.iter().map(|s| s.seconds).sum::<f64>()));
        s
    }

    /// Writes `report.json`, and `report.html` with its previews in `report_files/`, into `out` (the run folder
    /// the report describes: the pictures and the 3D view are read from its products).
    pub fn write(&self, out: &Path) -> anyhow::Result<()> {
        self.write_with(out, &ViewerLimits::default())
    }

    /// [`Report::write`] with the 3D view's decimation limits.
    pub fn write_with(&self, out: &Path, limits: &ViewerLimits) -> anyhow::Result<()> {
        nevstereo_io::write_atomic(&out.join("report.json"), &serde_json::to_vec_pretty(self)?)?;
        let page = html::page(self, out, limits)?;
        nevstereo_io::write_atomic(&out.join("report.html"), page.as_bytes())?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn report_json_has_the_stage_list_and_html_escapes() {
        let dir = tempfile::tempdir().unwrap();
        let mut r = Report { preset: "test".into(), input: "<x>".into(), ..Default::default() };
        r.stages.push(StageRecord {
            name: "sfm".into(),
            seconds: 0.0,
            skipped: true,
            not_needed: true,
            notes: vec![],
            rerun_reason: None,
        });
        r.stages.push(StageRecord {
            name: "coarse_field".into(),
            seconds: 1.5,
            skipped: true,
            not_needed: false,
            notes: vec![],
            rerun_reason: None,
        });
        r.metrics.insert("final_depth".into(), serde_json::json!({"absrel": 0.01}));
        r.write(dir.path()).unwrap();
        let j: serde_json::Value =
            serde_json::from_slice(&std::fs::read(dir.path().join("report.json")).unwrap()).unwrap();
        assert_eq!(j["stages"][0]["name"], "sfm");
        assert_eq!(j["stages"][0]["skipped"], true);
        assert_eq!(j["metrics"]["final_depth"]["absrel"], 0.01);
        let html = std::fs::read_to_string(dir.path().join("report.html")).unwrap();
        assert!(html.contains("&lt;x&gt;") && html.contains("absrel"));
        let t = r.timing_table();
        assert!(t.lines().any(|l| l.starts_with("sfm") && l.ends_with("(not needed)")), "{t}");
        assert!(t.lines().any(|l| l.starts_with("coarse_field") && l.ends_with("(reused)")), "{t}");
    }
}
