//! The report's plots, as inline SVG drawn by `plotters` (axes, ticks and labels): AbsRel stage by stage, the
//! per-frame AbsRel distributions against the sparse SfM depth's (Tables 9/10), the Mv-CG loss over its steps,
//! and the per-view rotation errors of the input and the refined poses.

use anyhow::{Result, anyhow};
use plotters::prelude::*;
use serde_json::{Map, Value};
use std::path::Path;

const W: u32 = 640;
const H: u32 = 320;
const FONT: &str = "sans-serif";

/// The depth products in pipeline order, with their short labels.
const DEPTH: &[(&str, &str)] = &[
    ("sparse_sfm_depth", "sparse SfM"),
    ("coarse_depth", "coarse"),
    ("r1_stereo_depth", "R1 stereo"),
    ("mvcg_depth", "Mv-CG"),
    ("completion_depth", "completion"),
    ("refined_field_depth", "refined"),
    ("final_depth", "final"),
];

fn err<E: std::fmt::Display>(e: E) -> anyhow::Error {
    anyhow!("drawing a plot: {e}")
}

fn get(m: &Map<String, Value>, p: &str, k: &str) -> Option<f64> {
    m.get(p)?.get(k)?.as_f64().filter(|v| v.is_finite())
}

/// Bars of `(label, value)` with the value written above each.
fn bars(title: &str, y_desc: &str, rows: &[(String, f64)]) -> Result<String> {
    let mut s = String::new();
    {
        let root = SVGBackend::with_string(&mut s, (W, H)).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        let ymax = rows.iter().map(|r| r.1).fold(0.0, f64::max).max(1e-9) * 1.18;
        let n = rows.len();
        let mut chart = ChartBuilder::on(&root)
            .caption(title, (FONT, 16))
            .margin(10)
            .x_label_area_size(36)
            .y_label_area_size(60)
            .build_cartesian_2d((0..n.saturating_sub(1)).into_segmented(), 0.0..ymax)
            .map_err(err)?;
        chart
            .configure_mesh()
            .disable_x_mesh()
            .x_desc("stage")
            .y_desc(y_desc)
            .x_labels(n)
            .x_label_formatter(&|v| match v {
                SegmentValue::CenterOf(i) | SegmentValue::Exact(i) => {
                    rows.get(*i).map(|r| r.0.clone()).unwrap_or_default()
                }
                SegmentValue::Last => String::new(),
            })
            .draw()
            .map_err(err)?;
        chart
            .draw_series(rows.iter().enumerate().map(|(i, (_, v))| {
                let mut r = Rectangle::new(
                    [(SegmentValue::Exact(i), 0.0), (SegmentValue::Exact(i + 1), *v)],
                    RGBColor(70, 110, 180).filled(),
                );
                r.set_margin(0, 0, 10, 10);
                r
            }))
            .map_err(err)?;
        chart
            .draw_series(rows.iter().enumerate().map(|(i, (_, v))| {
                Text::new(format!("{v:.4}"), (SegmentValue::CenterOf(i), *v + ymax * 0.02), (FONT, 12))
            }))
            .map_err(err)?;
        root.present().map_err(err)?;
    }
    Ok(s)
}

/// AbsRel of every depth product, stage by stage.
pub fn absrel_by_stage(m: &Map<String, Value>) -> Result<Option<String>> {
    let rows: Vec<(String, f64)> =
        DEPTH.iter().filter_map(|(p, l)| get(m, p, "absrel").map(|v| (l.to_string(), v))).collect();
    if rows.is_empty() {
        return Ok(None);
    }
    bars("Depth AbsRel against GT, stage by stage (lower is better)", "AbsRel", &rows).map(Some)
}

/// The per-frame AbsRel distribution of each product (mean, with a whisker of one standard deviation) against
/// the sparse SfM depth's (Tables 9/10).
pub fn distributions(m: &Map<String, Value>) -> Result<Option<String>> {
    let Some(Value::Object(d)) = m.get("distribution_vs_sparse_sfm") else { return Ok(None) };
    let rows: Vec<(String, f64, f64)> = DEPTH
        .iter()
        .filter_map(|(p, l)| Some((l.to_string(), get(d, p, "mean_a")?, get(d, p, "std_a").unwrap_or(0.0))))
        .collect();
    let sparse = DEPTH.iter().find_map(|(p, _)| Some((get(d, p, "mean_b")?, get(d, p, "std_b").unwrap_or(0.0))));
    let (Some((sb, sd)), false) = (sparse, rows.is_empty()) else { return Ok(None) };
    let mut all = vec![("sparse SfM".to_string(), sb, sd)];
    all.extend(rows);
    let mut s = String::new();
    {
        let root = SVGBackend::with_string(&mut s, (W, H)).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        let ymax = all.iter().map(|r| r.1 + r.2).fold(0.0, f64::max).max(1e-9) * 1.15;
        let n = all.len();
        let mut chart = ChartBuilder::on(&root)
            .caption("Per-frame AbsRel: mean and one standard deviation (Tables 9/10)", (FONT, 16))
            .margin(10)
            .x_label_area_size(36)
            .y_label_area_size(60)
            .build_cartesian_2d((0..n.saturating_sub(1)).into_segmented(), 0.0..ymax)
            .map_err(err)?;
        chart
            .configure_mesh()
            .disable_x_mesh()
            .x_desc("depth product")
            .y_desc("per-frame AbsRel")
            .x_labels(n)
            .x_label_formatter(&|v| match v {
                SegmentValue::CenterOf(i) | SegmentValue::Exact(i) => {
                    all.get(*i).map(|r| r.0.clone()).unwrap_or_default()
                }
                SegmentValue::Last => String::new(),
            })
            .draw()
            .map_err(err)?;
        let c = RGBColor(200, 80, 40);
        chart
            .draw_series(
                all.iter()
                    .enumerate()
                    .map(|(i, (_, mean, _))| Circle::new((SegmentValue::CenterOf(i), *mean), 4, c.filled())),
            )
            .map_err(err)?;
        for (i, (_, mean, sd)) in all.iter().enumerate() {
            chart
                .draw_series(LineSeries::new(
                    [(SegmentValue::CenterOf(i), (mean - sd).max(0.0)), (SegmentValue::CenterOf(i), mean + sd)],
                    c.stroke_width(2),
                ))
                .map_err(err)?;
        }
        root.present().map_err(err)?;
    }
    Ok(Some(s))
}

/// A line chart of several series over steps, on a log scale when `log`.
fn lines(title: &str, x_desc: &str, y_desc: &str, series: &[(String, Vec<(f64, f64)>)], log: bool) -> Result<String> {
    let pts = series.iter().flat_map(|s| s.1.iter());
    let (mut x0, mut x1, mut y0, mut y1) = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
    for &(x, y) in pts {
        (x0, x1, y0, y1) = (x0.min(x), x1.max(x), y0.min(y), y1.max(y));
    }
    if x1 <= x0 {
        x1 = x0 + 1.0;
    }
    let colours = [RGBColor(70, 110, 180), RGBColor(200, 80, 40), RGBColor(60, 150, 80), RGBColor(140, 80, 170)];
    let mut s = String::new();
    {
        let root = SVGBackend::with_string(&mut s, (W, H)).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        let mut b = ChartBuilder::on(&root);
        b.caption(title, (FONT, 16)).margin(10).x_label_area_size(36).y_label_area_size(70);
        macro_rules! finish {
            ($chart:expr) => {{
                let mut chart = $chart;
                chart.configure_mesh().x_desc(x_desc).y_desc(y_desc).draw().map_err(err)?;
                for (k, (name, pts)) in series.iter().enumerate() {
                    let c = colours[k % colours.len()];
                    chart
                        .draw_series(LineSeries::new(pts.iter().copied(), c.stroke_width(2)))
                        .map_err(err)?
                        .label(name.as_str())
                        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], c.stroke_width(2)));
                }
                chart
                    .configure_series_labels()
                    .background_style(WHITE.mix(0.85))
                    .border_style(BLACK.mix(0.3))
                    .draw()
                    .map_err(err)?;
            }};
        }
        if log {
            let (lo, hi) = (y0.max(1e-12) * 0.8, (y1 * 1.25).max(y0.max(1e-12) * 2.0));
            finish!(b.build_cartesian_2d(x0..x1, (lo..hi).log_scale()).map_err(err)?);
        } else {
            let pad = ((y1 - y0) * 0.1).max(1e-9);
            finish!(b.build_cartesian_2d(x0..x1, (y0 - pad).max(0.0)..y1 + pad).map_err(err)?);
        }
        root.present().map_err(err)?;
    }
    Ok(s)
}

/// The Mv-CG loss (and its terms) over the optimisation's steps, from `mvcg_log.jsonl`.
pub fn mvcg_loss(log: &Path) -> Result<Option<String>> {
    let text = std::fs::read_to_string(log).map_err(|e| anyhow!("reading {}: {e}", log.display()))?;
    let mut series: Vec<(String, Vec<(f64, f64)>)> =
        ["loss", "loss_geo", "loss_vote", "loss_nerf"].iter().map(|k| (k.to_string(), vec![])).collect();
    for (n, line) in text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty()) {
        let v: Value = serde_json::from_str(line).map_err(|e| anyhow!("{} line {}: {e}", log.display(), n + 1))?;
        let Some(step) = v.get("step").and_then(Value::as_f64) else { continue };
        for (k, pts) in &mut series {
            if let Some(y) = v.get(k.as_str()).and_then(Value::as_f64).filter(|y| y.is_finite() && *y > 0.0) {
                pts.push((step, y));
            }
        }
    }
    series.retain(|s| s.1.len() >= 2);
    if series.is_empty() {
        return Ok(None);
    }
    lines("Mv-CG loss over its steps", "step", "loss (log scale)", &series, true).map(Some)
}

/// The rotation error of each view's input and refined pose against GT (degrees).
pub fn pose_errors(m: &Map<String, Value>) -> Result<Option<String>> {
    let per_view = |p: &str| -> Option<Vec<(f64, f64)>> {
        let a = m.get(p)?.get("rot_err")?.as_array()?;
        Some(a.iter().enumerate().filter_map(|(i, v)| Some((i as f64, v.as_f64()?))).collect())
    };
    let series: Vec<(String, Vec<(f64, f64)>)> = [("input poses", "input_poses"), ("refined poses", "refined_poses")]
        .into_iter()
        .filter_map(|(l, p)| per_view(p).filter(|v| v.len() >= 2).map(|v| (l.to_string(), v)))
        .collect();
    if series.is_empty() {
        return Ok(None);
    }
    lines(
        "Rotation error against GT, per view (after the Sim(3) alignment)",
        "view",
        "rotation error (degrees)",
        &series,
        false,
    )
    .map(Some)
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn plots_have_axes_labels_and_one_bar_per_stage() {
        let mut m = Map::new();
        m.insert("coarse_depth".into(), json!({"absrel": 0.0859}));
        m.insert("final_depth".into(), json!({"absrel": 0.1068}));
        let svg = absrel_by_stage(&m).unwrap().unwrap();
        let text = |svg: &str, t: &str| svg.contains(&format!(">\n{t}\n</text>"));
        assert!(svg.starts_with("<svg") && text(&svg, "AbsRel") && text(&svg, "coarse"), "{svg}");
        assert!(text(&svg, "final") && text(&svg, "0.1068") && text(&svg, "stage"), "{svg}");
        // two bars (the background, the plot area and the two bars are the rectangles filled)
        assert_eq!(svg.matches("fill=\"#466EB4\"").count(), 2, "{svg}");
        assert!(absrel_by_stage(&Map::new()).unwrap().is_none());
        m.insert("input_poses".into(), json!({"rot_err": [0.3, 0.4, 0.2]}));
        m.insert("refined_poses".into(), json!({"rot_err": [0.1, 0.2, 0.1]}));
        let svg = pose_errors(&m).unwrap().unwrap();
        assert!(text(&svg, "refined poses") && text(&svg, "rotation error (degrees)"), "{svg}");
        let dir = tempfile::tempdir().unwrap();
        let log = dir.path().join("mvcg_log.jsonl");
        std::fs::write(
            &log,
            "{\"step\":0,\"loss\":0.5,\"loss_geo\":0.4}\n{\"step\":1,\"loss\":0.2,\"loss_geo\":0.1}\n",
        )
        .unwrap();
        let svg = mvcg_loss(&log).unwrap().unwrap();
        assert!(text(&svg, "loss_geo") && text(&svg, "step"), "{svg}");
        std::fs::write(&log, "{\"step\":0,\"loss\":0.5}\nnot json\n").unwrap();
        assert!(mvcg_loss(&log).unwrap_err().to_string().contains("line 2"));
    }
}
