//! The run report: `report.json` (machine-readable) and `report.html` (timings, metrics, figures).

use crate::stage::StageRecord;
use serde::{Deserialize, Serialize};
use std::path::Path;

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

    /// Writes `report.json` and `report.html` into `out`.
    pub fn write(&self, out: &Path) -> anyhow::Result<()> {
        nevstereo_io::write_atomic(&out.join("report.json"), &serde_json::to_vec_pretty(self)?)?;
        nevstereo_io::write_atomic(&out.join("report.html"), self.html().as_bytes())?;
        Ok(())
    }

    fn html(&self) -> String {
        let esc = |s: &str| s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;");
        let mut h = String::from(
            "<!doctype html><html><head><meta charset=\"utf-8\"><title>nevstereo report</title><style>\
             body{font-family:sans-serif;max-width:1100px;margin:2em auto;color:#222}table{border-collapse:collapse;margin:1em 0}\
             td,th{border:1px solid #ccc;padding:4px 10px;text-align:right}th{background:#f0f0f0}td:first-child{text-align:left}\
             figure{display:inline-block;margin:6px}img{max-width:320px;image-rendering:pixelated}</style></head><body>",
        );
        h.push_str(&format!(
            "<h1>nevstereo report</h1><p>input <code>{}</code>, preset <b>{}</b>, nevstereo {}</p>",
            esc(&self.input),
            esc(&self.preset),
            esc(&self.nevstereo_version)
        ));
        h.push_str("<h2>Stages</h2><table><tr><th>stage</th><th>seconds</th><th>reused</th><th>notes</th></tr>");
        for st in &self.stages {
            h.push_str(&format!(
                "<tr><td>{}</td><td>{:.1}</td><td>{}</td><td style=\"text-align:left\">{}</td></tr>",
                esc(&st.name),
                st.seconds,
                match (st.not_needed, st.skipped) {
                    (true, _) => "not needed",
                    (false, true) => "yes",
                    _ => "",
                },
                esc(&st.notes.join("; "))
            ));
        }
        h.push_str(&format!("<tr><th>total</th><th>{:.1}</th><th></th><th></th></tr></table>", self.total_seconds));
        if !self.metrics.is_empty() {
            h.push_str(
                "<h2>Metrics against ground truth</h2><table><tr><th>product</th><th>metric</th><th>value</th></tr>",
            );
            for (product, v) in &self.metrics {
                if let Some(obj) = v.as_object() {
                    for (k, x) in obj {
                        if x.is_number() {
                            h.push_str(&format!(
                                "<tr><td>{}</td><td>{}</td><td>{:.5}</td></tr>",
                                esc(product),
                                esc(k),
                                x.as_f64().unwrap_or(f64::NAN)
                            ));
                        }
                    }
                }
            }
            h.push_str("</table>");
        }
        if !self.warnings.is_empty() {
            h.push_str("<h2>Warnings</h2><ul>");
            for w in &self.warnings {
                h.push_str(&format!("<li>{}</li>", esc(w)));
            }
            h.push_str("</ul>");
        }
        if !self.figures.is_empty() {
            h.push_str("<h2>Figures</h2>");
            for (path, caption) in &self.figures {
                h.push_str(&format!(
                    "<figure><img src=\"{}\" alt=\"{}\"><figcaption>{}</figcaption></figure>",
                    esc(path),
                    esc(caption),
                    esc(caption)
                ));
            }
        }
        h.push_str("</body></html>\n");
        h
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
