//! `report.html`: one page that opens from disk (no server, no network), its sections in the order people look:
//! the claims, the 3D view, the depth stage by stage, the per-view pictures, the held-out renders, Mv-CG, the
//! metric tables, the stages' timings.

use super::run_folder::RunFolder;
use super::tables::{self, esc};
use super::{Report, ViewerLimits, pictures, plots, viewer};
use anyhow::{Context, Result};
use std::path::Path;

const STYLE: &str = "body{font-family:system-ui,sans-serif;max-width:1200px;margin:1.5em auto;padding:0 1em;color:#222}\
h2{border-bottom:1px solid #ddd;padding-bottom:4px;margin-top:1.6em}table{border-collapse:collapse;margin:0.6em 0}\
td,th{border:1px solid #ccc;padding:3px 8px;text-align:right;font-size:13px}th{background:#f0f0f0}\
td:first-child,td.l{text-align:left}.scroll{overflow-x:auto}\
table.claims td{font-size:15px}tr.holds td:last-child{color:#176d2c;font-weight:bold}tr.fails td:last-child{color:#b3261e;font-weight:bold}\
figure{display:inline-block;margin:3px;vertical-align:top}figcaption{font-size:11px;color:#555;max-width:170px}\
.strip img{width:160px;image-rendering:pixelated}.strip{display:flex;flex-wrap:wrap;align-items:flex-start}\
.view h3{font-size:14px;margin:10px 0 2px}.note{color:#666;font-size:13px}.warn{color:#b3261e}\
#nv-wrap{display:flex;gap:10px;flex-wrap:wrap}#nv-canvas{width:820px;max-width:100%;height:520px;border:1px solid #ccc;cursor:grab}\
#nv-panel{width:330px}#nv-panel img{width:160px;image-rendering:pixelated}#nv-panel h4{margin:4px 0}\
.nv-thumbs img{width:64px;margin:1px;border:2px solid transparent;cursor:pointer;image-rendering:pixelated}\
.nv-thumbs img.sel{border-color:#e0b000}.legend span{display:inline-block;width:12px;height:12px;margin:0 3px 0 10px;vertical-align:middle}\
svg{max-width:100%}";

/// A section's HTML, or, when it cannot be made, a note in the page and a warning in the log.
fn section(name: &str, r: Result<String>) -> String {
    match r {
        Ok(s) => s,
        Err(e) => {
            tracing::warn!("report: the section '{name}' is left out: {e:#}");
            format!("<p class=\"warn\">{} could not be shown: {}</p>", esc(name), esc(&format!("{e:#}")))
        }
    }
}

fn viewer_section(rf: &RunFolder, files: &Path, limits: &ViewerLimits) -> Result<String> {
    let views = pictures::view_files(rf, files)?;
    let Some(data) = viewer::data(rf, &views, limits)? else { return Ok(String::new()) };
    let mut toggles = String::new();
    for (key, label, colour, present) in [
        ("mesh", "mesh", None, data.get("mesh").is_some()),
        ("points", "fused points", None, data.get("points").is_some()),
        ("input", "input poses", Some("#d9591a"), true),
        ("refined", "refined poses", Some("#1a73e6"), data["frusta"].get("refined").is_some()),
    ] {
        if present {
            let swatch = colour.map(|c| format!("<span style=\"background:{c}\"></span>")).unwrap_or_default();
            toggles.push_str(&format!(
                "<label>{swatch}<input type=\"checkbox\" class=\"nv-layer\" id=\"nv-layer-{key}\" checked> {label}</label> "
            ));
        }
    }
    let mut about = vec![];
    if let Some(m) = data.get("mesh") {
        about.push(format!("mesh: {} triangles", m["faces"]));
    }
    if let Some(p) = data.get("points") {
        about.push(format!("points: {} of {}", p["count"], p["of"]));
    }
    let mut thumbs = String::new();
    for (i, v) in views.iter().enumerate() {
        if let Some(src) = &v.image {
            thumbs.push_str(&format!(
                "<img class=\"nv-thumb\" data-view=\"{i}\" src=\"{}\" alt=\"{}\" title=\"{}\">",
                esc(src),
                esc(&v.name),
                esc(&v.name)
            ));
        }
    }
    Ok(format!(
        "<h2>3D view</h2><p class=\"legend\">{toggles}</p><p class=\"note\">drag: orbit; right or shift drag: pan; \
         wheel: zoom; click a frustum or a thumbnail to see that view. {}</p><div id=\"nv-wrap\"><canvas id=\"nv-canvas\">\
         </canvas><div id=\"nv-panel\"></div></div><div class=\"nv-thumbs\">{thumbs}</div>\
         <script type=\"application/json\" id=\"nv-data\">{}</script><script>{}</script>",
        esc(&about.join("; ")),
        viewer::script_json(&data),
        viewer::VIEWER_JS
    ))
}

fn plots_section(r: &Report) -> Result<String> {
    let mut h = String::new();
    for svg in [plots::absrel_by_stage(&r.metrics)?, plots::distributions(&r.metrics)?].into_iter().flatten() {
        h.push_str(&format!("<figure>{svg}</figure>"));
    }
    Ok(h)
}

fn mvcg_section(r: &Report, rf: &RunFolder) -> Result<String> {
    let mut h = String::new();
    if let Some(log) = rf.stage_file("mvcg", "mvcg_log.jsonl")
        && let Some(svg) = plots::mvcg_loss(&log)?
    {
        h.push_str(&format!("<figure>{svg}</figure>"));
    }
    if let Some(svg) = plots::pose_errors(&r.metrics)? {
        h.push_str(&format!("<figure>{svg}</figure>"));
    }
    Ok(h)
}

/// The whole page; the pictures are written into `out/report_files/` (made anew).
pub fn page(r: &Report, out: &Path, limits: &ViewerLimits) -> Result<String> {
    let files = out.join(super::REPORT_FILES);
    if files.exists() {
        std::fs::remove_dir_all(&files).with_context(|| format!("clearing {}", files.display()))?;
    }
    std::fs::create_dir_all(&files).with_context(|| format!("creating {}", files.display()))?;
    let rf = RunFolder::open(out, r.gt.as_deref())?;
    let mut h = format!(
        "<!doctype html><html lang=\"en\"><head><meta charset=\"utf-8\"><title>nevstereo report</title>\
         <style>{STYLE}</style></head><body><h1>nevstereo report</h1><p>input <code>{}</code>, preset <b>{}</b>, \
         nevstereo {}{}</p>",
        esc(&r.input),
        esc(&r.preset),
        esc(&r.nevstereo_version),
        r.gt.as_ref().map(|g| format!(", evaluated against <code>{}</code>", esc(g))).unwrap_or_default()
    );
    if !r.claims.is_empty() {
        h.push_str("<h2>The paper's claims on this scene</h2>");
        h.push_str(&tables::claims(&r.claims));
    }
    h.push_str(&section("the 3D view", viewer_section(&rf, &files, limits)));
    if out.join("orbit.gif").is_file() {
        h.push_str(
            "<h2>The refined field from around the scene</h2><figure><img src=\"orbit.gif\" alt=\"an orbit of the \
             refined field\" style=\"width:320px;image-rendering:pixelated\"><figcaption>an orbit fitted to the \
             cameras (<code>nevstereo render field --data poses --orbit N</code> renders more; \
             <code>nevstereo view .</code> renders it live)</figcaption></figure>",
        );
    }
    let plots = section("the depth plots", plots_section(r));
    if !plots.is_empty() {
        h.push_str(&format!("<h2>Depth, stage by stage</h2>{plots}"));
    }
    let views = section("the per-view pictures", pictures::views_section(&rf, &files));
    if !views.is_empty() {
        h.push_str(&format!(
            "<h2>Views</h2><p class=\"note\">Depth on one colour scale per row (the GT's 2nd to 98th percentile where \
             there is GT); grey: no value. Error maps: relative error on one scale per row.</p>{views}"
        ));
    }
    let held = section("the held-out renders", pictures::heldout_section(&rf, &files));
    if !held.is_empty() {
        h.push_str(&format!("<h2>Held-out views</h2>{held}"));
    }
    let mvcg = section("the Mv-CG plots", mvcg_section(r, &rf));
    if !mvcg.is_empty() {
        h.push_str(&format!("<h2>Mv-CG</h2>{mvcg}"));
    }
    if !r.metrics.is_empty() {
        h.push_str("<h2>Metrics against ground truth</h2>");
        h.push_str(&tables::metrics(&r.metrics));
    }
    h.push_str("<h2>Stages</h2>");
    h.push_str(&tables::stages(r));
    if !r.warnings.is_empty() {
        h.push_str("<h2>Warnings</h2><ul>");
        for w in &r.warnings {
            h.push_str(&format!("<li>{}</li>", esc(w)));
        }
        h.push_str("</ul>");
    }
    let figures: Vec<&(String, String)> = r.figures.iter().filter(|(p, _)| out.join(p).is_file()).collect();
    if !figures.is_empty() {
        h.push_str("<h2>Figures</h2><div class=\"strip\">");
        for (path, caption) in figures {
            h.push_str(&format!(
                "<figure><img src=\"{}\" alt=\"{}\"><figcaption>{}</figcaption></figure>",
                esc(path),
                esc(caption),
                esc(caption)
            ));
        }
        h.push_str("</div>");
    }
    h.push_str("</body></html>\n");
    Ok(h)
}
