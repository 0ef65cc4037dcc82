//! The page of `nevstereo view`: the report's 3D view (`viewer.js`, its data in `<script id="nv-data">`) and the
//! live panel (`live.js`), which asks the server for renders of the field at the 3D view's camera.

use nevstereo_pipeline::report::VIEWER_JS;
use serde_json::Value;

/// The live panel's script.
const LIVE_JS: &str = include_str!("live.js");

const STYLE: &str = "body{font-family:system-ui,sans-serif;margin:1em;color:#222}\
#nv-wrap{display:flex;gap:10px;flex-wrap:wrap;align-items:flex-start}\
#nv-canvas{width:640px;max-width:100%;height:480px;border:1px solid #ccc;cursor:grab}\
#nv-live{width:640px;height:480px;border:1px solid #ccc;background:#111;image-rendering:pixelated;object-fit:contain}\
.note{color:#666;font-size:13px}label{margin-right:12px}";

fn esc(s: &str) -> String {
    s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;").replace('"', "&quot;")
}

/// The whole page for `data` (the viewer's JSON).
pub fn page(label: &str, data: &Value) -> String {
    let mut toggles = String::new();
    for (key, name, present) in [
        ("mesh", "mesh", data.get("mesh").is_some()),
        ("points", "points", data.get("points").is_some()),
        ("input", "cameras", true),
    ] {
        if present {
            toggles.push_str(&format!(
                "<label><input type=\"checkbox\" class=\"nv-layer\" id=\"nv-layer-{key}\" checked> {name}</label>"
            ));
        }
    }
    format!(
        "<!doctype html><html lang=\"en\"><head><meta charset=\"utf-8\"><title>nevstereo view</title>\
         <style>{STYLE}</style></head><body><h1>nevstereo view</h1><p>{}</p><p>{toggles}\
         <label>field output <select id=\"nv-live-output\"><option value=\"rgb\">colour</option>\
         <option value=\"depth\">median depth</option><option value=\"accumulation\">accumulation</option></select></label>\
         <label>width <select id=\"nv-live-width\"><option>160</option><option selected>320</option>\
         <option>640</option></select></label></p>\
         <p class=\"note\">drag: orbit; right or shift drag: pan; wheel: zoom. The right panel is the field rendered \
         at the left view's camera: a quarter size while it moves, full size when it stops.</p>\
         <div id=\"nv-wrap\"><canvas id=\"nv-canvas\"></canvas><img id=\"nv-live\" alt=\"the field's render\"></div>\
         <p id=\"nv-live-status\" class=\"note\">waiting for the first render</p>\
         <script type=\"application/json\" id=\"nv-data\">{}</script><script>{VIEWER_JS}</script><script>{LIVE_JS}</script>\
         </body></html>\n",
        esc(label),
        data.to_string().replace("</", "<\\/")
    )
}
