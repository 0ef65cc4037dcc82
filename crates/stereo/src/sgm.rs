//! Semi-Global Matching (Hirschmueller, TPAMI 2008), built in.
//!
//! - Matching cost: Hamming distance of census transforms (default window 9x7, 62 bits) of the grey images.
//! - Aggregation along 8 paths, `L_r(p,d) = C(p,d) + min(L_r(p-r,d), L_r(p-r,d+-1) + P1, min_k L_r(p-r,k) + P2)
//!   - min_k L_r(p-r,k)`, with P2 adapted to the grey-value step along the path
//!   (`P2 = max(P1, P2' * gamma / (gamma + |I_p - I_{p-r}|))`).
//! - Winner-take-all with the uniqueness ratio, sub-pixel parabola fit, left-right check against the right-view
//!   disparities taken from the same aggregated volume, speckle filter, then an optional fill of the invalid
//!   pixels from the background side (marked [`PixelState::Filled`]).
//!
//! Implementation: costs and path values are `i16` (bounded by `C_max + P2`, the 8-path sum stays far below
//! `i16::MAX`); the inner loops run over contiguous disparity slices and are auto-vectorised (AVX2 when the CPU
//! has it, chosen at run time). Two sweeps run in parallel: one top-down (left-to-right, top, top-left,
//! top-right paths), one bottom-up (the four opposite paths). Each image row's partial sum is handed over
//! through a per-row slot: whichever sweep reaches a row second adds the two halves and does the
//! winner-take-all for that row at once, so the aggregated volume is written once and read once, and the
//! two sweeps balance themselves wherever they meet.

use crate::post::{fill_background, speckle_filter};
use crate::{Disparity, Matcher, PixelState, StereoError, check_pair, to_gray255};
use nevstereo_geom::Image;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::sync::Mutex;

/// Parameters of [`Sgm`]. Defaults are tuned on the Middlebury pairs in `shared/data/stereo`
/// (Hirschmueller's method; the paper does not fix values for census costs).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SgmConfig {
    /// Census window width (odd; `width * height - 1 <= 64`).
    pub census_width: u32,
    /// Census window height (odd).
    pub census_height: u32,
    /// Penalty for a disparity change of one pixel along a path (census cost units = bits).
    pub p1: u16,
    /// Penalty for a larger disparity change, before the gradient adaptation.
    pub p2: u16,
    /// Grey-value scale (0..255) of the P2 adaptation: `P2 = max(P1, P2' * gamma / (gamma + |dI|))`;
    /// 0 disables the adaptation.
    pub p2_gamma: f32,
    /// Uniqueness ratio in percent: a pixel is rejected when a disparity more than one pixel away from the best
    /// has an aggregated cost within this margin of the best (`S_d (100 - u) < S_best 100`).
    pub uniqueness: u32,
    /// Maximum difference (pixels) between the left disparity and the right-view disparity at the matched pixel;
    /// negative disables the left-right check.
    pub lr_max_diff: i32,
    /// Reject pixels whose best disparity is the first or the last of the range (0 or `max_disp - 1`): the true
    /// minimum may lie outside the range, and no parabola can be fitted (OpenCV also drops disparity 0).
    pub reject_range_ends: bool,
    /// Sub-pixel refinement by a parabola through the costs at `d - 1, d, d + 1`.
    pub subpixel: bool,
    /// Connected regions (4-neighbours within `speckle_range`) of at most this many pixels are removed; 0 disables.
    pub speckle_window: u32,
    /// Maximum disparity step inside one speckle region (pixels).
    pub speckle_range: f32,
    /// Fill invalid pixels along each row from the background side (the smaller of the nearest valid disparities
    /// to the left and right; only one side at the image borders). Filled pixels are marked
    /// [`PixelState::Filled`], never [`PixelState::Valid`].
    pub fill: bool,
    /// Cost used for disparities that look outside the right image (`d > x`); `None` = half the census bits.
    pub border_cost: Option<u16>,
}

impl Default for SgmConfig {
    fn default() -> Self {
        Self {
            census_width: 9,
            census_height: 7,
            p1: 10,
            p2: 120,
            p2_gamma: 20.0,
            uniqueness: 10,
            lr_max_diff: 1,
            reject_range_ends: true,
            subpixel: true,
            speckle_window: 100,
            speckle_range: 2.0,
            fill: true,
            border_cost: None,
        }
    }
}

impl SgmConfig {
    /// Checks the ranges of the parameters.
    pub fn validate(&self) -> Result<(), StereoError> {
        let (cw, ch) = (self.census_width, self.census_height);
        if cw % 2 == 0 || ch % 2 == 0 || cw == 0 || ch == 0 {
            return Err(StereoError::Config(format!("census window {cw}x{ch} must have odd sides")));
        }
        if cw * ch > 65 {
            return Err(StereoError::Config(format!("census window {cw}x{ch} has more than 64 neighbours")));
        }
        if self.p1 == 0 || self.p2 < self.p1 {
            return Err(StereoError::Config(format!("need 0 < p1 <= p2, got p1 {} p2 {}", self.p1, self.p2)));
        }
        let cmax = cw * ch - 1;
        if 8 * (cmax + 2 * self.p2 as u32 + self.p1 as u32 + 1) >= 16384 {
            return Err(StereoError::Config(format!("p2 {} too large for 16-bit costs", self.p2)));
        }
        if self.uniqueness >= 100 {
            return Err(StereoError::Config(format!("uniqueness {} must be < 100 (percent)", self.uniqueness)));
        }
        if !(self.p2_gamma >= 0.0 && self.p2_gamma.is_finite()) {
            return Err(StereoError::Config(format!("p2_gamma {} must be >= 0", self.p2_gamma)));
        }
        if let Some(b) = self.border_cost
            && b as u32 > cmax
        {
            return Err(StereoError::Config(format!("border_cost {b} exceeds the census maximum {cmax}")));
        }
        Ok(())
    }
}

/// The Semi-Global Matcher.
#[derive(Clone, Debug, Default)]
pub struct Sgm {
    /// Its parameters.
    pub config: SgmConfig,
}

impl Sgm {
    /// A matcher with the given parameters.
    pub fn new(config: SgmConfig) -> Self {
        Self { config }
    }
}

impl Matcher for Sgm {
    fn name(&self) -> String {
        "sgm".into()
    }

    fn compute(&self, left: &Image<f32>, right: &Image<f32>, max_disp: u32) -> Result<Disparity, StereoError> {
        check_pair(left, right, max_disp)?;
        self.config.validate()?;
        let c = &self.config;
        let (w, h, nd) = (left.width as usize, left.height as usize, max_disp as usize);
        let t0 = std::time::Instant::now();
        let gl = to_gray255(left);
        let gr = to_gray255(right);
        let cl = census(&gl, w, h, c.census_width as usize, c.census_height as usize);
        let mut crr = census(&gr, w, h, c.census_width as usize, c.census_height as usize);
        crr.par_chunks_mut(w).for_each(|row| row.reverse());
        let bits = c.census_width * c.census_height - 1;
        let g8: Vec<u8> = gl.iter().map(|&v| v.round().clamp(0.0, 255.0) as u8).collect();
        let ctx = Ctx {
            w,
            h,
            nd,
            ndp: nd.div_ceil(LANES) * LANES,
            pad_cost: (bits + c.p2 as u32 + c.p1 as u32 + 1) as i16,
            cl: &cl,
            crr: &crr,
            gray: &g8,
            p1: c.p1 as i16,
            p2_lut: std::array::from_fn(|di| {
                if c.p2_gamma > 0.0 {
                    let p = c.p2 as f32 * c.p2_gamma / (c.p2_gamma + di as f32);
                    (p as i16).max(c.p1 as i16)
                } else {
                    c.p2 as i16
                }
            }),
            border: c.border_cost.map(|b| b as i16).unwrap_or((bits / 2) as i16),
            uniqueness: c.uniqueness as i32,
            reject_ends: c.reject_range_ends,
            lr: c.lr_max_diff,
            subpixel: c.subpixel,
        };
        let t1 = t0.elapsed();
        let slots: Vec<Mutex<Option<Vec<i16>>>> = (0..h).map(|_| Mutex::new(None)).collect();
        let (ra, rb) = rayon::join(|| sweep_dispatch(&ctx, true, &slots), || sweep_dispatch(&ctx, false, &slots));
        let t2 = t0.elapsed();
        let mut out = Disparity::invalid(w as u32, h as u32);
        let nra = ra.len();
        for (y, row) in ra.into_iter().chain(rb) {
            out.disp.data[y * w..(y + 1) * w].copy_from_slice(&row);
        }
        if c.speckle_window > 0 {
            speckle_filter(&mut out.disp.data, w, h, c.speckle_window as usize, c.speckle_range);
        }
        for (s, d) in out.state.data.iter_mut().zip(&out.disp.data) {
            *s = if d.is_finite() { PixelState::Valid as u8 } else { PixelState::Invalid as u8 };
        }
        if c.fill {
            fill_background(&mut out);
        }
        tracing::debug!(census = ?t1, sweeps = ?(t2 - t1), post = ?(t0.elapsed() - t2), rows_down = nra, rows_up = h - nra, "sgm timing");
        Ok(out)
    }
}

/// Census transform: bit k of pixel p is set when neighbour k of the window is darker than p (borders
/// replicated). Bits are ordered row by row of the window, the centre skipped.
pub fn census(gray: &[f32], w: usize, h: usize, cw: usize, ch: usize) -> Vec<u64> {
    let mut out = vec![0u64; w * h];
    out.par_chunks_mut(w).enumerate().for_each(|(y, row)| census_row_dispatch(gray, w, h, cw, ch, y, row));
    out
}

fn census_row_dispatch(gray: &[f32], w: usize, h: usize, cw: usize, ch: usize, y: usize, row: &mut [u64]) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: `census_row_avx2` only requires AVX2, which the running CPU has (checked just above);
            // its body is the safe generic `census_row`.
            return unsafe { census_row_avx2(gray, w, h, cw, ch, y, row) };
        }
    }
    census_row(gray, w, h, cw, ch, y, row)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn census_row_avx2(gray: &[f32], w: usize, h: usize, cw: usize, ch: usize, y: usize, row: &mut [u64]) {
    census_row(gray, w, h, cw, ch, y, row)
}

/// One row of the census transform; loops over the window offsets outside and over x inside. The bits are
/// gathered in two `u32` halves (same lane width as the `f32` comparisons, so the loop vectorises fully).
#[inline(always)]
fn census_row(gray: &[f32], w: usize, h: usize, cw: usize, ch: usize, y: usize, row: &mut [u64]) {
    let (rx, ry) = (cw / 2, ch / 2);
    let pw = w + 2 * rx;
    let mut pad = vec![0f32; pw];
    let mut lo = vec![0u32; w];
    let mut hi = vec![0u32; w];
    let centre = &gray[y * w..(y + 1) * w];
    let mut bit = 0usize;
    for j in 0..ch {
        let yy = (y as isize + j as isize - ry as isize).clamp(0, h as isize - 1) as usize;
        let src = &gray[yy * w..(yy + 1) * w];
        pad[..rx].fill(src[0]);
        pad[rx..rx + w].copy_from_slice(src);
        pad[rx + w..].fill(src[w - 1]);
        for dx in 0..cw {
            if j == ry && dx == rx {
                continue;
            }
            let nb = &pad[dx..dx + w];
            let acc = if bit < 32 { &mut lo } else { &mut hi };
            for ((o, &n), &c) in acc.iter_mut().zip(nb).zip(centre) {
                *o = (*o << 1) | (n < c) as u32;
            }
            bit += 1;
        }
    }
    for ((o, &l), &hv) in row.iter_mut().zip(&lo).zip(&hi) {
        *o = ((hv as u64) << 32) | l as u64;
    }
}

/// Everything a sweep reads.
struct Ctx<'a> {
    w: usize,
    h: usize,
    /// Disparities searched.
    nd: usize,
    /// `nd` rounded up to a multiple of [`LANES`].
    ndp: usize,
    /// Cost of the padding disparities `nd..ndp`: above every real path value (`C_max + P2`).
    pad_cost: i16,
    /// Left census, row-major.
    cl: &'a [u64],
    /// Right census with every row reversed: `crr[y * w + (w - 1 - x)] = census_right(x, y)`.
    crr: &'a [u64],
    /// Left grey values 0..255, rounded.
    gray: &'a [u8],
    p1: i16,
    /// P2 by the absolute grey-value step along the path.
    p2_lut: [i16; 256],
    border: i16,
    uniqueness: i32,
    reject_ends: bool,
    lr: i32,
    subpixel: bool,
}

impl Ctx<'_> {
    #[inline(always)]
    fn p2_at(&self, a: u8, b: u8) -> i16 {
        self.p2_lut[a.abs_diff(b) as usize]
    }
}

#[inline(always)]
fn slice_min(s: &[i16]) -> i16 {
    s.iter().copied().fold(i16::MAX, i16::min)
}

/// Index of the first element equal to `m` (which must occur); chunked so that the search vectorises.
#[inline(always)]
fn first_index_of(s: &[i16], m: i16) -> usize {
    for (k, c) in s.chunks(16).enumerate() {
        if c.iter().fold(false, |f, &v| f | (v == m)) {
            return k * 16 + c.iter().position(|&v| v == m).unwrap_or(0);
        }
    }
    0
}

/// Value beside the two ends of every stored path vector, so that `prev[d - 1]` and `prev[d + 1]` exist for
/// every `d`; large enough never to be a minimum, small enough that `+ P1` cannot overflow.
const SENTINEL: i16 = 16384;

/// Disparity count rounded up to whole SIMD vectors; the extra disparities get a cost above every real path
/// value (see [`Ctx::pad_cost`]) so they never win and never lower a neighbour.
const LANES: usize = 16;

/// One path step over a padded disparity vector: `out[1 + d] = cost[d] + min(prev[1 + d], prev[d] + p1,
/// prev[2 + d] + p1, prev_min + p2) - prev_min` for `d in 0..cost.len()` (`prev` and `out` hold sentinels at
/// both ends); `acc[d]` gets the value added (or set, when `SET`). Returns the minimum of the new values.
#[inline(always)]
fn path_step<const SET: bool>(
    cost: &[i16],
    prev: &[i16],
    prev_min: i16,
    p1: i16,
    p2: i16,
    out: &mut [i16],
    acc: &mut [i16],
) -> i16 {
    let n = cost.len();
    let mp2 = prev_min + p2;
    let (a, b, e) = (&prev[..n], &prev[1..n + 1], &prev[2..n + 2]);
    let (o, ac) = (&mut out[1..n + 1], &mut acc[..n]);
    let mut m = i16::MAX;
    for i in 0..n {
        let v = b[i].min(a[i] + p1).min(e[i] + p1).min(mp2);
        let r = cost[i] + v - prev_min;
        o[i] = r;
        ac[i] = if SET { r } else { ac[i] + r };
        m = m.min(r);
    }
    m
}

/// A path's first pixel: `out[1 + d] = cost[d]` (added to `acc`, or set when `SET`).
#[inline(always)]
fn path_start<const SET: bool>(cost: &[i16], out: &mut [i16], acc: &mut [i16]) -> i16 {
    let n = cost.len();
    let (o, ac) = (&mut out[1..n + 1], &mut acc[..n]);
    let mut m = i16::MAX;
    for i in 0..n {
        let r = cost[i];
        o[i] = r;
        ac[i] = if SET { r } else { ac[i] + r };
        m = m.min(r);
    }
    m
}

type RowResult = (usize, Vec<f32>);

fn sweep_dispatch(ctx: &Ctx, down: bool, slots: &[Mutex<Option<Vec<i16>>>]) -> Vec<RowResult> {
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::is_x86_feature_detected as has;
        if has!("avx512f") && has!("avx512bw") && has!("avx512vl") && has!("avx512vpopcntdq") && has!("popcnt") {
            // SAFETY: `sweep_avx512` only requires the instruction sets listed in its `target_feature`, which
            // the running CPU has (checked just above); its body is the safe generic `sweep`.
            return unsafe { sweep_avx512(ctx, down, slots) };
        }
        if has!("avx2") && has!("popcnt") {
            // SAFETY: as above, for AVX2 and POPCNT.
            return unsafe { sweep_avx2(ctx, down, slots) };
        }
    }
    sweep(ctx, down, slots)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512bw,avx512vl,avx512vpopcntdq,popcnt")]
fn sweep_avx512(ctx: &Ctx, down: bool, slots: &[Mutex<Option<Vec<i16>>>]) -> Vec<RowResult> {
    sweep(ctx, down, slots)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,popcnt")]
fn sweep_avx2(ctx: &Ctx, down: bool, slots: &[Mutex<Option<Vec<i16>>>]) -> Vec<RowResult> {
    sweep(ctx, down, slots)
}

/// One sweep over all rows: top-down (`down`: left-to-right, top, top-left, top-right paths) or bottom-up
/// (right-to-left, bottom, bottom-right, bottom-left). Returns the rows whose winner-take-all it did.
/// The vertical and diagonal paths keep the previous row's values in `prev` and write the current row into
/// `cur`; the two are swapped after each row.
#[inline(always)]
fn sweep(ctx: &Ctx, down: bool, slots: &[Mutex<Option<Vec<i16>>>]) -> Vec<RowResult> {
    let (w, h, nd, ndp) = (ctx.w, ctx.h, ctx.nd, ctx.ndp);
    let st = ndp + 2; // stride of stored path vectors (sentinels at both ends)
    let (p1, gray) = (ctx.p1, ctx.gray);
    let (cl_all, crr_all) = (ctx.cl, ctx.crr);
    // 0: vertical (dx 0), 1: diagonal from x - 1, 2: diagonal from x + 1
    let mut prev: [Vec<i16>; 3] = std::array::from_fn(|_| vec![SENTINEL; w * st]);
    let mut cur: [Vec<i16>; 3] = std::array::from_fn(|_| vec![SENTINEL; w * st]);
    let mut prev_min: [Vec<i16>; 3] = [vec![0; w], vec![0; w], vec![0; w]];
    let mut cur_min: [Vec<i16>; 3] = [vec![0; w], vec![0; w], vec![0; w]];
    let mut cost = vec![ctx.pad_cost; ndp];
    let mut hprev = vec![SENTINEL; st];
    let mut hcur = vec![SENTINEL; st];
    let mut sum = vec![0i16; w * ndp];
    let mut spare: Vec<Vec<i16>> = Vec::new();
    let mut results = Vec::new();
    let mut wta = WtaScratch::new(w);
    for k in 0..h {
        let y = if down { k } else { h - 1 - k };
        let g = &gray[y * w..(y + 1) * w];
        let gp = if k == 0 {
            g
        } else {
            let yp = if down { y - 1 } else { y + 1 };
            &gray[yp * w..(yp + 1) * w]
        };
        let cl = &cl_all[y * w..(y + 1) * w];
        let crr = &crr_all[y * w..(y + 1) * w];
        let mut hmin = 0i16;
        for j in 0..w {
            let x = if down { j } else { w - 1 - j };
            // census costs of pixel x; `cost[nd..]` keeps the padding cost
            {
                let c = cl[x];
                let n = (x + 1).min(nd);
                let base = w - 1 - x;
                let (head, tail) = cost[..nd].split_at_mut(n);
                for (o, &r) in head.iter_mut().zip(&crr[base..base + n]) {
                    *o = (c ^ r).count_ones() as i16;
                }
                tail.fill(ctx.border);
            }
            let s = &mut sum[x * ndp..(x + 1) * ndp];
            // horizontal path, previous pixel x - 1 (down) or x + 1 (up)
            hmin = if j == 0 {
                path_start::<true>(&cost, &mut hcur, s)
            } else {
                let xp = if down { x - 1 } else { x + 1 };
                path_step::<true>(&cost, &hprev, hmin, p1, ctx.p2_at(g[x], g[xp]), &mut hcur, s)
            };
            std::mem::swap(&mut hprev, &mut hcur);
            for (q, dx) in [(0usize, 0isize), (1, -1), (2, 1)] {
                let xp = x as isize + dx;
                let o = &mut cur[q][x * st..(x + 1) * st];
                let m = if k == 0 || xp < 0 || xp >= w as isize {
                    path_start::<false>(&cost, o, s)
                } else {
                    let xp = xp as usize;
                    let pv = &prev[q][xp * st..(xp + 1) * st];
                    path_step::<false>(&cost, pv, prev_min[q][xp], p1, ctx.p2_at(g[x], gp[xp]), o, s)
                };
                cur_min[q][x] = m;
            }
        }
        std::mem::swap(&mut prev, &mut cur);
        std::mem::swap(&mut prev_min, &mut cur_min);
        // hand the row over, or combine it with the other sweep's half
        let other = {
            let mut slot = slots[y].lock().unwrap_or_else(|e| e.into_inner());
            match slot.take() {
                None => {
                    let fresh = spare.pop().unwrap_or_else(|| vec![0i16; w * ndp]);
                    *slot = Some(std::mem::replace(&mut sum, fresh));
                    None
                }
                Some(o) => Some(o),
            }
        };
        if let Some(o) = other {
            results.push((y, wta.row(ctx, &sum, &o)));
            spare.push(o);
        }
    }
    results
}

/// Scratch buffers of the winner-take-all.
struct WtaScratch {
    /// Right-view minimum aggregated cost, indexed by `w - 1 - x_right`.
    rmin: Vec<i16>,
    /// Best integer disparity per pixel of the row.
    best: Vec<u16>,
}

impl WtaScratch {
    fn new(w: usize) -> Self {
        Self { rmin: vec![0; w], best: vec![0; w] }
    }

    /// Winner-take-all of one row of the aggregated costs `sa[x * ndp + d] + sb[x * ndp + d]` (the halves of the
    /// two sweeps, added here); NaN = invalid.
    #[inline(always)]
    fn row(&mut self, ctx: &Ctx, sa: &[i16], sb: &[i16]) -> Vec<f32> {
        let (w, nd) = (ctx.w, ctx.nd);
        self.rmin.fill(i16::MAX);
        let mut out = vec![f32::NAN; w];
        let ndp = ctx.ndp;
        let mut tmp = vec![0i16; ndp];
        for (x, (a, b)) in sa.chunks_exact(ndp).zip(sb.chunks_exact(ndp)).enumerate() {
            for ((t, &a), &b) in tmp.iter_mut().zip(a).zip(b) {
                *t = a + b;
            }
            let sx = &tmp[..nd];
            // right-view minima: x_right = x - d, stored at w - 1 - x + d
            let n = (x + 1).min(nd);
            let base = w - 1 - x;
            for (r, &v) in self.rmin[base..base + n].iter_mut().zip(&sx[..n]) {
                *r = (*r).min(v);
            }
            // argmin (first minimum) through a packed (cost, index) key; costs are >= 0
            let m = slice_min(sx);
            let bd = first_index_of(sx, m);
            self.best[x] = bd as u16;
            if bd > x {
                continue; // the match would lie outside the right image
            }
            if ctx.reject_ends && (bd == 0 || bd + 1 == nd) {
                continue; // the minimum may lie outside the searched range
            }
            if ctx.uniqueness > 0 {
                let lo = if bd >= 2 { slice_min(&sx[..bd - 1]) } else { i16::MAX };
                let hi = if bd + 2 < nd { slice_min(&sx[bd + 2..]) } else { i16::MAX };
                let second = lo.min(hi) as i32;
                if second * (100 - ctx.uniqueness) < m as i32 * 100 {
                    continue;
                }
            }
            let mut d = bd as f32;
            if ctx.subpixel && bd > 0 && bd + 1 < nd {
                let (a, b, c) = (sx[bd - 1] as i32, m as i32, sx[bd + 1] as i32);
                let den = (a + c - 2 * b).max(1);
                d += (a - c) as f32 / (2 * den) as f32;
            }
            out[x] = d;
        }
        if ctx.lr >= 0 {
            // the right pixel x - d passes when its own minimum along its diagonal lies within lr of d
            let lr = ctx.lr as usize;
            for (x, o) in out.iter_mut().enumerate() {
                if o.is_nan() {
                    continue;
                }
                let bd = self.best[x] as usize;
                let xr = x - bd;
                let target = self.rmin[w - 1 - xr];
                let lo = bd.saturating_sub(lr);
                let hi = (bd + lr).min(nd - 1).min(w - 1 - xr);
                let ok = (lo..=hi).any(|d| sa[(xr + d) * ndp + d] + sb[(xr + d) * ndp + d] == target);
                if !ok {
                    *o = f32::NAN;
                }
            }
        }
        out
    }
}
