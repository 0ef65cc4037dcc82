//! The `confident_stereo` rule of `[final_depth]` on one view: the R2 stereo depth where its multi-view votes
//! support it and it agrees with the refined field's own depth, blended with that depth; the field's depth
//! elsewhere.

use crate::config::FinalDepthConfig;
use anyhow::{Result, bail};
use nevstereo_geom::DepthMap;

/// The `confident_stereo` rule of `[final_depth]` on one view (`conf`: the R2 stereo depth's multi-view
/// confidence, votes over `num_neighbors`; `th`: the `[final_confidence]` thresholds). Per pixel, the stereo depth
/// `s` enters where it has at least `th.min_votes` votes and, with `cfg.max_rel_diff = Some(t)`, agrees with the
/// refined field's depth `f` within `|s - f| <= t f`: there the depth is `w s + (1 - w) f`, `w` =
/// `cfg.stereo_weight`; the stereo depth alone where the field has none; the field's depth everywhere else (0
/// where neither has one).
pub fn final_depth(
    stereo: &DepthMap,
    field: &DepthMap,
    conf: &nevstereo_geom::ConfidenceMap,
    num_neighbors: usize,
    th: &nevstereo_mvcg::VoteThresholds,
    cfg: &FinalDepthConfig,
) -> Result<DepthMap> {
    if !stereo.same_size(field) || !stereo.same_size(conf) {
        bail!(
            "final depth: the stereo depth is {}x{}, the field's {}x{}, the confidence map {}x{}",
            stereo.width,
            stereo.height,
            field.width,
            field.height,
            conf.width,
            conf.height
        );
    }
    let min_conf = th.min_confidence(num_neighbors);
    let data = stereo
        .data
        .iter()
        .zip(&field.data)
        .zip(&conf.data)
        .map(|((&s, &f), &c)| {
            let confident = c >= min_conf && DepthMap::valid_depth(s);
            if !DepthMap::valid_depth(f) {
                return if confident { s } else { 0.0 };
            }
            let agrees = cfg.max_rel_diff.is_none_or(|t| ((s - f) as f64).abs() <= t * f as f64);
            if !(confident && agrees) {
                return f;
            }
            let w = cfg.stereo_weight;
            (w * s as f64 + (1.0 - w) * f as f64) as f32
        })
        .collect();
    Ok(DepthMap { data, ..stereo.clone() })
}

#[cfg(test)]
mod tests {
    use super::*;
    use nevstereo_geom::Image;

    #[test]
    fn confident_stereo_else_field() {
        let s = DepthMap::from_vec(4, 1, 1, vec![1.0, 2.0, 0.0, 4.0]).unwrap();
        let f = DepthMap::from_vec(4, 1, 1, vec![1.5, 2.5, 3.5, f32::NAN]).unwrap();
        // votes out of 4 neighbours, at least 2
        let th = nevstereo_mvcg::VoteThresholds { min_votes: 2, ..Default::default() };
        let conf = |v: [f32; 4]| Image::from_vec(4, 1, 1, v.map(|x| x / 4.0).to_vec()).unwrap();
        let cfg = |w: f64| FinalDepthConfig { stereo_weight: w, max_rel_diff: None, ..Default::default() };
        let d = final_depth(&s, &f, &conf([2.0, 1.0, 4.0, 0.0]), 4, &th, &cfg(1.0)).unwrap();
        assert_eq!(d.data, vec![1.0, 2.5, 3.5, 0.0]);
        // the blend where confident; stereo alone where the field has no depth
        let c = conf([2.0, 1.0, 2.0, 3.0]);
        let d = final_depth(&s, &f, &c, 4, &th, &cfg(0.5)).unwrap();
        assert_eq!(d.data, vec![1.25, 2.5, 3.5, 4.0]);
        // the agreement test: 1.0 against 1.5 differs by 33% of the field's depth
        let gate = |t: f64| FinalDepthConfig { max_rel_diff: Some(t), ..cfg(0.5) };
        assert_eq!(final_depth(&s, &f, &c, 4, &th, &gate(0.3)).unwrap().data, vec![1.5, 2.5, 3.5, 4.0]);
        assert_eq!(final_depth(&s, &f, &c, 4, &th, &gate(0.34)).unwrap().data[0], 1.25);
        // the default gate (15%): pixel 0 is the field's
        let d = final_depth(&s, &f, &c, 4, &th, &FinalDepthConfig::default()).unwrap();
        assert_eq!(d.data, vec![1.5, 2.5, 3.5, 4.0]);
        let e = final_depth(&s, &DepthMap::new(3, 1, 1), &c, 4, &th, &cfg(0.5)).unwrap_err().to_string();
        assert!(e.contains("4x1") && e.contains("3x1"), "{e}");
    }
}
