//! The report's tables: the demo's claims, the stages, and the metrics stage by stage (rows = products in
//! pipeline order, columns = metrics; integers as integers).

use super::{Claim, Report};
use serde_json::{Map, Value};

/// Escapes text for HTML.
pub fn esc(s: &str) -> String {
    s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;").replace('"', "&quot;")
}

/// The claims table: claim, measured, holds / does not hold.
pub fn claims(rows: &[Claim]) -> String {
    let mut h = String::from(
        "<table class=\"claims\"><tr><th>the paper's claim on the demo scene</th><th>measured</th><th>verdict</th></tr>",
    );
    for c in rows {
        h.push_str(&format!(
            "<tr class=\"{}\"><td>{}</td><td>{}</td><td>{}</td></tr>",
            if c.holds { "holds" } else { "fails" },
            esc(&c.claim),
            esc(&c.measured),
            if c.holds { "holds" } else { "does not hold" }
        ));
    }
    h.push_str("</table>");
    h
}

/// The stage timing table.
pub fn stages(r: &Report) -> String {
    let mut h = String::from("<table><tr><th>stage</th><th>seconds</th><th>reused</th><th>notes</th></tr>");
    for st in &r.stages {
        h.push_str(&format!(
            "<tr><td>{}</td><td>{:.1}</td><td>{}</td><td class=\"l\">{}</td></tr>",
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
    h.push_str(&format!("<tr><th>total</th><th>{:.1}</th><th></th><th></th></tr></table>", r.total_seconds));
    h
}

/// The metric groups, each with its products in pipeline order.
const GROUPS: &[(&str, &[&str])] = &[
    (
        "Depth",
        &[
            "sparse_sfm_depth",
            "coarse_depth",
            "r1_stereo_depth",
            "mvcg_depth",
            "completion_depth",
            "refined_field_depth",
            "final_depth",
        ],
    ),
    ("Poses", &["input_poses", "refined_poses"]),
    ("Held-out views", &["coarse_nvs", "refined_nvs"]),
    ("Mesh", &["mesh", "mesh_whole_scene"]),
];

/// A metric value as shown: integers as integers, other numbers with four significant digits, text as is.
pub fn format_value(v: &Value) -> Option<String> {
    match v {
        Value::Number(n) if n.is_i64() || n.is_u64() => Some(n.to_string()),
        Value::Number(n) => n.as_f64().map(|x| {
            if x == 0.0 || !x.is_finite() {
                format!("{x}")
            } else if x.abs() < 1e-4 || x.abs() >= 1e6 {
                format!("{x:.3e}")
            } else {
                // four significant digits
                let decimals = (3 - x.abs().log10().floor() as i32).clamp(0, 8) as usize;
                format!("{x:.decimals$}")
            }
        }),
        Value::String(s) => Some(s.clone()),
        Value::Bool(b) => Some(b.to_string()),
        _ => None,
    }
}

/// The columns of one product: its scalar metrics, nested maps flattened one level (`median_scaled.absrel`,
/// `f1@0.0139` for threshold-keyed maps); arrays are left to the plots.
fn flatten(v: &Value) -> Vec<(String, Value)> {
    let mut out = vec![];
    let Some(o) = v.as_object() else { return out };
    for (k, x) in o {
        match x {
            Value::Object(inner) => {
                for (k2, y) in inner {
                    if y.is_number() || y.is_string() {
                        let name = match k2.parse::<f64>() {
                            Ok(t) => format!("{k}@{t:.4}"),
                            Err(_) => format!("{k}.{k2}"),
                        };
                        out.push((name, y.clone()));
                    }
                }
            }
            Value::Array(_) | Value::Null => {}
            _ => out.push((k.clone(), x.clone())),
        }
    }
    out
}

/// One table: rows = products, columns = the union of their metrics in first-seen order.
fn table(title: &str, rows: &[(String, &Value)]) -> String {
    let flat: Vec<(String, Vec<(String, Value)>)> = rows.iter().map(|(n, v)| (n.clone(), flatten(v))).collect();
    let mut cols: Vec<String> = vec![];
    // numbers first, then text columns (what they were measured against)
    for want_text in [false, true] {
        for (_, f) in &flat {
            for (k, v) in f {
                if v.is_string() == want_text && !cols.contains(k) {
                    cols.push(k.clone());
                }
            }
        }
    }
    let mut h = format!("<h3>{}</h3><div class=\"scroll\"><table class=\"metrics\"><tr><th>product</th>", esc(title));
    for c in &cols {
        h.push_str(&format!("<th>{}</th>", esc(c)));
    }
    h.push_str("</tr>");
    for (name, f) in &flat {
        h.push_str(&format!("<tr><td>{}</td>", esc(name)));
        for c in &cols {
            let cell = f.iter().find(|(k, _)| k == c).and_then(|(_, v)| format_value(v)).unwrap_or_default();
            h.push_str(&format!("<td>{}</td>", esc(&cell)));
        }
        h.push_str("</tr>");
    }
    h.push_str("</table></div>");
    h
}

/// The metrics, one table per group (depth, poses, held-out views, mesh, the distribution comparison, the rest).
pub fn metrics(m: &Map<String, Value>) -> String {
    let mut h = String::new();
    let mut used: Vec<&str> = vec![];
    for (title, products) in GROUPS {
        let rows: Vec<(String, &Value)> =
            products.iter().filter_map(|p| m.get(*p).map(|v| (p.to_string(), v))).collect();
        used.extend(products.iter());
        if !rows.is_empty() {
            h.push_str(&table(title, &rows));
        }
    }
    if let Some(Value::Object(d)) = m.get("distribution_vs_sparse_sfm") {
        used.push("distribution_vs_sparse_sfm");
        let rows: Vec<(String, &Value)> = d.iter().map(|(k, v)| (k.clone(), v)).collect();
        if !rows.is_empty() {
            h.push_str(&table(
                "Per-frame AbsRel against the sparse SfM depth's (Tables 9/10: a = product, b = sparse)",
                &rows,
            ));
        }
    }
    let rest: Vec<(String, &Value)> =
        m.iter().filter(|(k, _)| !used.contains(&k.as_str())).map(|(k, v)| (k.clone(), v)).collect();
    if !rest.is_empty() {
        h.push_str(&table("Other", &rest));
    }
    h
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn metrics_are_laid_out_stage_by_stage_with_integers_as_integers() {
        let mut m = Map::new();
        m.insert("final_depth".into(), json!({"absrel": 0.1068, "n_frames": 24, "median_scaled": {"absrel": 0.5}}));
        m.insert("coarse_depth".into(), json!({"absrel": 0.0859, "n_frames": 24, "delta_1_05": 0.6}));
        m.insert("mesh".into(), json!({"f1": {"0.013931742105709933": 0.42}, "against": "GT <content>"}));
        m.insert("input_poses".into(), json!({"rot_err": [0.1, 0.2], "ate_sim3": 0.00159}));
        let h = metrics(&m);
        // rows in pipeline order, whatever the map's order
        let (c, f) = (h.find("<td>coarse_depth</td>").unwrap(), h.find("<td>final_depth</td>").unwrap());
        assert!(c < f, "{h}");
        assert!(h.contains("<td>24</td>") && !h.contains("24.0"), "{h}");
        assert!(h.contains("<th>median_scaled.absrel</th>") && h.contains("<th>f1@0.0139</th>"), "{h}");
        // a product without a metric of another has an empty cell
        assert!(h.contains("<td>final_depth</td><td>0.1068</td><td></td><td>24</td><td>0.5000</td>"), "{h}");
        assert!(h.contains("<td>0.001590</td>") && !h.contains("rot_err") && h.contains("GT &lt;content&gt;"), "{h}");
        assert_eq!(format_value(&json!(3.0)).unwrap(), "3.000");
        assert_eq!(format_value(&json!(2.5e-6)).unwrap(), "2.500e-6");
        assert_eq!(format_value(&json!(7)).unwrap(), "7");
    }

    #[test]
    fn claims_say_holds_or_does_not_hold() {
        let h = claims(&[
            Claim { claim: "a".into(), measured: "1 vs 2".into(), holds: true },
            Claim { claim: "b".into(), measured: "3".into(), holds: false },
        ]);
        assert!(h.contains("<td>a</td><td>1 vs 2</td><td>holds</td>"), "{h}");
        assert!(h.contains("<td>b</td><td>3</td><td>does not hold</td>"), "{h}");
    }
}
