//! The [`Backend`] trait: the kernels ported to the GPU so far (hash-grid encode forward and backward to the
//! table, MLP forward and backward, compositing forward and backward, proposal resampling, the colour,
//! distortion and interlevel losses, Adam) over a backend's own buffers, implemented by [`Cpu`] (today's CPU kernels, unchanged, on host
//! vectors) and [`Gpu`] (the WGSL twins on device buffers). Code written once over the trait runs on either;
//! `crates/field/tests/gpu_kernels.rs` runs one such round on both and compares them.

use super::cpu::adam::{AdamHyper, Segment};
use super::cpu::composite::{composite_backward, composite_forward};
use super::cpu::encode::{EncodeBatch, GridLayout};
use super::cpu::losses::{charbonnier, distortion, interlevel, squared};
use super::cpu::mlp::{MlpLayout, mlp_backward, mlp_forward};
use super::cpu::resample::sample_intervals;
use super::gpu::composite::RAY_OUT;
use super::gpu::{self, DeviceBuffer, Gpu, GpuError};
use bytemuck::Pod;
use rayon::prelude::*;

/// Kernels over device buffers. Layouts are those of the CPU kernels (see [`super::cpu::encode`]).
pub trait Backend {
    /// A buffer of `T` living on the backend.
    type Buffer<T: Pod>;
    /// What a kernel or transfer can fail with.
    type Error: std::error::Error + Send + Sync + 'static;

    /// The backend's name for logs and reports (the adapter's for a GPU).
    fn name(&self) -> String;
    /// A buffer holding a copy of `data`.
    fn upload<T: Pod>(&self, name: &str, data: &[T]) -> Result<Self::Buffer<T>, Self::Error>;
    /// A buffer of `len` zeros.
    fn zeros<T: Pod>(&self, name: &str, len: usize) -> Result<Self::Buffer<T>, Self::Error>;
    /// Overwrites `buf` with `data` (same length).
    fn write<T: Pod>(&self, buf: &mut Self::Buffer<T>, data: &[T]) -> Result<(), Self::Error>;
    /// A host copy of `buf`.
    fn read<T: Pod>(&self, buf: &Self::Buffer<T>) -> Result<Vec<T>, Self::Error>;

    /// Encodes `pts.len / group` rows level-major into `out` (as [`super::cpu::encode::encode_forward`]).
    fn encode_forward(
        &self,
        layout: &GridLayout,
        table: &Self::Buffer<f32>,
        pts: &Self::Buffer<[f32; 3]>,
        group: usize,
        aw: Option<&Self::Buffer<f32>>,
        out: &mut Self::Buffer<f32>,
    ) -> Result<(), Self::Error>;

    /// `grad += d loss / d table` for the level-major output gradient `gout` (as
    /// [`super::cpu::encode::encode_backward`] with one part).
    fn encode_backward(
        &self,
        layout: &GridLayout,
        pts: &Self::Buffer<[f32; 3]>,
        group: usize,
        aw: Option<&Self::Buffer<f32>>,
        gout: &Self::Buffer<f32>,
        grad: &mut Self::Buffer<f32>,
    ) -> Result<(), Self::Error>;

    /// The gradients with respect to the points (`gpts`) and, with weights, the per-level weights (`gaw`) for
    /// the level-major output gradient `gout`, written (as [`super::cpu::encode::encode_backward_points`] into
    /// zeroed outputs).
    #[allow(clippy::too_many_arguments)]
    fn encode_backward_points(
        &self,
        layout: &GridLayout,
        table: &Self::Buffer<f32>,
        pts: &Self::Buffer<[f32; 3]>,
        group: usize,
        aw: Option<&Self::Buffer<f32>>,
        gout: &Self::Buffer<f32>,
        gpts: &mut Self::Buffer<[f32; 3]>,
        gaw: Option<&mut Self::Buffer<f32>>,
    ) -> Result<(), Self::Error>;

    /// MLP forward (as [`super::cpu::mlp::mlp_forward`]); returns the offset of the raw output in `acts`.
    fn mlp_forward(
        &self,
        mlp: &MlpLayout,
        params: &Self::Buffer<f32>,
        x: &Self::Buffer<f32>,
        rows: usize,
        acts: &mut Self::Buffer<f32>,
    ) -> Result<usize, Self::Error>;

    /// MLP backward (as [`super::cpu::mlp::mlp_backward`]): parameter gradients added into `grad`, d loss / d x
    /// of the first `cols` input columns into `gx` when given.
    fn mlp_backward(
        &self,
        mlp: &MlpLayout,
        params: &Self::Buffer<f32>,
        x: &Self::Buffer<f32>,
        rows: usize,
        acts: &Self::Buffer<f32>,
        gout: &Self::Buffer<f32>,
        grad: &mut Self::Buffer<f32>,
        gx: Option<(&mut Self::Buffer<f32>, usize)>,
        scratch: &mut Self::Buffer<f32>,
    ) -> Result<(), Self::Error>;

    /// Compositing forward of `rays` rays of `n` samples (as [`super::cpu::composite::composite_forward`] per
    /// ray): weights into `w`, [`RAY_OUT`] values per ray into `out` (see [`super::gpu::composite::ray_output`]).
    fn composite_forward(
        &self,
        rays: usize,
        n: usize,
        t: &Self::Buffer<f32>,
        sigma: &Self::Buffer<f32>,
        rgb: Option<&Self::Buffer<f32>>,
        bg: [f32; 3],
        w: &mut Self::Buffer<f32>,
        out: &mut Self::Buffer<f32>,
    ) -> Result<(), Self::Error>;

    /// Compositing backward (as [`super::cpu::composite::composite_backward`] per ray).
    fn composite_backward(
        &self,
        rays: usize,
        n: usize,
        t: &Self::Buffer<f32>,
        sigma: &Self::Buffer<f32>,
        rgb: Option<&Self::Buffer<f32>>,
        bg: [f32; 3],
        w: &Self::Buffer<f32>,
        g_rgb: &Self::Buffer<f32>,
        g_w: Option<&Self::Buffer<f32>>,
        g_sigma: &mut Self::Buffer<f32>,
        g_c: Option<&mut Self::Buffer<f32>>,
    ) -> Result<(), Self::Error>;

    /// Proposal resampling of `rays` rays (as [`super::cpu::resample::sample_intervals`] per ray): step
    /// functions `s` (rays x (m + 1)), `w` (rays x m) annealed by `anneal`, the ray's `jitter` (rays); `n + 1`
    /// edges per ray into `out` (rays x (n + 1)).
    fn sample_intervals(
        &self,
        rays: usize,
        m: usize,
        n: usize,
        s: &Self::Buffer<f32>,
        w: &Self::Buffer<f32>,
        anneal: f32,
        jitter: &Self::Buffer<f32>,
        out: &mut Self::Buffer<f32>,
    ) -> Result<(), Self::Error>;

    /// Colour losses per ray (as [`super::cpu::losses::charbonnier`] and [`super::cpu::losses::squared`]):
    /// the Charbonnier gradient times `scale` into `g` (rays x 3), `[charbonnier, squared error]` per ray into
    /// `loss` (rays x 2).
    fn rgb_losses(
        &self,
        rays: usize,
        pred: &Self::Buffer<f32>,
        target: &Self::Buffer<f32>,
        eps: f32,
        scale: f32,
        g: &mut Self::Buffer<f32>,
        loss: &mut Self::Buffer<f32>,
    ) -> Result<(), Self::Error>;

    /// Distortion loss per ray of `n` intervals (as [`super::cpu::losses::distortion`]): `scale * d/d w` added
    /// into `g` (rays x n), the loss per ray into `loss` (rays).
    fn distortion(
        &self,
        rays: usize,
        n: usize,
        s: &Self::Buffer<f32>,
        w: &Self::Buffer<f32>,
        scale: f32,
        g: &mut Self::Buffer<f32>,
        loss: &mut Self::Buffer<f32>,
    ) -> Result<(), Self::Error>;

    /// Interlevel loss per ray for one proposal level of `m` intervals against the NeRF level's `n` (as
    /// [`super::cpu::losses::interlevel`]): `scale * d/d w_prop` added into `g` (rays x m), the loss per ray
    /// into `loss` (rays).
    fn interlevel(
        &self,
        rays: usize,
        n: usize,
        m: usize,
        s_nerf: &Self::Buffer<f32>,
        w_nerf: &Self::Buffer<f32>,
        s_prop: &Self::Buffer<f32>,
        w_prop: &Self::Buffer<f32>,
        radius: f32,
        eps: f32,
        scale: f32,
        g: &mut Self::Buffer<f32>,
        loss: &mut Self::Buffer<f32>,
    ) -> Result<(), Self::Error>;

    /// One Adam step (as [`super::cpu::adam::adam_step`]): the gradient is consumed and zeroed.
    fn adam_step(
        &self,
        params: &mut Self::Buffer<f32>,
        grad: &mut Self::Buffer<f32>,
        m: &mut Self::Buffer<f32>,
        v: &mut Self::Buffer<f32>,
        step: u64,
        lr: f64,
        h: &AdamHyper,
        segments: &[Segment],
    ) -> Result<(), Self::Error>;
}

/// Rows per block of the [`Cpu`] backend's MLP: fixed, so that its gradient sums do not depend on the threads.
pub const MLP_BLOCK: usize = 1024;

/// [`mlp_forward`] over blocks of [`MLP_BLOCK`] rows on all threads (each row's values as one call's).
fn mlp_forward_blocks(mlp: &MlpLayout, params: &[f32], x: &[f32], rows: usize, acts: &mut [f32]) -> usize {
    let nl = mlp.num_layers();
    if rows <= MLP_BLOCK {
        return mlp_forward(mlp, params, x, rows, acts);
    }
    let cin = mlp.in_dim();
    let blocks: Vec<Vec<f32>> = (0..rows.div_ceil(MLP_BLOCK))
        .into_par_iter()
        .map(|bi| {
            let (r0, nb) = (bi * MLP_BLOCK, MLP_BLOCK.min(rows - bi * MLP_BLOCK));
            let mut a = vec![0.0f32; mlp.act_len(nb)];
            mlp_forward(mlp, params, &x[r0 * cin..(r0 + nb) * cin], nb, &mut a);
            a
        })
        .collect();
    for (bi, a) in blocks.iter().enumerate() {
        let (r0, nb) = (bi * MLP_BLOCK, MLP_BLOCK.min(rows - bi * MLP_BLOCK));
        for l in 0..nl {
            let (d, src, dst) = (mlp.dims[l + 1], mlp.act_offset(nb, l), mlp.act_offset(rows, l));
            acts[dst + r0 * d..dst + (r0 + nb) * d].copy_from_slice(&a[src..src + nb * d]);
        }
    }
    mlp.act_offset(rows, nl - 1)
}

/// [`mlp_backward`] over blocks of [`MLP_BLOCK`] rows on all threads: the blocks' parameter gradients added in
/// block order, their input gradients into their rows.
fn mlp_backward_blocks(
    mlp: &MlpLayout,
    params: &[f32],
    x: &[f32],
    rows: usize,
    acts: &[f32],
    gout: &[f32],
    grad: &mut [f32],
    gx: Option<(&mut [f32], usize)>,
    scratch: &mut [f32],
) {
    if rows <= MLP_BLOCK {
        return mlp_backward(mlp, params, x, rows, acts, gout, grad, gx, scratch);
    }
    let (nl, cin, od) = (mlp.num_layers(), mlp.in_dim(), mlp.out_dim());
    let maxw = mlp.dims.iter().copied().max().unwrap_or(1);
    let cols = gx.as_ref().map(|g| g.1);
    let parts: Vec<(Vec<f32>, Vec<f32>)> = (0..rows.div_ceil(MLP_BLOCK))
        .into_par_iter()
        .map(|bi| {
            let (r0, nb) = (bi * MLP_BLOCK, MLP_BLOCK.min(rows - bi * MLP_BLOCK));
            let mut a = vec![0.0f32; mlp.act_len(nb)];
            for l in 0..nl {
                let (d, dst, src) = (mlp.dims[l + 1], mlp.act_offset(nb, l), mlp.act_offset(rows, l));
                a[dst..dst + nb * d].copy_from_slice(&acts[src + r0 * d..src + (r0 + nb) * d]);
            }
            let (mut g, mut sc) = (vec![0.0f32; mlp.params], vec![0.0f32; 2 * nb * maxw]);
            let mut gxb = vec![0.0f32; nb * cols.unwrap_or(0)];
            let xb = &x[r0 * cin..(r0 + nb) * cin];
            let gb = &gout[r0 * od..(r0 + nb) * od];
            mlp_backward(mlp, params, xb, nb, &a, gb, &mut g, cols.map(|c| (gxb.as_mut_slice(), c)), &mut sc);
            (g, gxb)
        })
        .collect();
    let mut gx = gx;
    for (bi, (g, gxb)) in parts.iter().enumerate() {
        for (a, v) in grad.iter_mut().zip(g) {
            *a += *v;
        }
        if let Some((gxs, c)) = gx.as_mut() {
            let r0 = bi * MLP_BLOCK;
            gxs[r0 * *c..r0 * *c + gxb.len()].copy_from_slice(gxb);
        }
    }
}

/// The CPU reference backend: host vectors and the kernels of [`super::cpu`] (the MLP in blocks of
/// [`MLP_BLOCK`] rows, the per-ray kernels rays in parallel).
#[derive(Clone, Copy, Debug, Default)]
pub struct Cpu;

impl Backend for Cpu {
    type Buffer<T: Pod> = Vec<T>;
    type Error = std::convert::Infallible;

    fn name(&self) -> String {
        format!("cpu ({} threads)", rayon::current_num_threads())
    }
    fn upload<T: Pod>(&self, _name: &str, data: &[T]) -> Result<Vec<T>, Self::Error> {
        Ok(data.to_vec())
    }
    fn zeros<T: Pod>(&self, _name: &str, len: usize) -> Result<Vec<T>, Self::Error> {
        Ok(vec![T::zeroed(); len])
    }
    fn write<T: Pod>(&self, buf: &mut Vec<T>, data: &[T]) -> Result<(), Self::Error> {
        assert_eq!(buf.len(), data.len(), "writing a buffer of another length");
        buf.copy_from_slice(data);
        Ok(())
    }
    fn read<T: Pod>(&self, buf: &Vec<T>) -> Result<Vec<T>, Self::Error> {
        Ok(buf.clone())
    }
    fn encode_forward(
        &self,
        layout: &GridLayout,
        table: &Vec<f32>,
        pts: &Vec<[f32; 3]>,
        group: usize,
        aw: Option<&Vec<f32>>,
        out: &mut Vec<f32>,
    ) -> Result<(), Self::Error> {
        // in blocks of rows on all threads ([`super::cpu::encode::encode_forward_par`], each block level-major),
        // then the blocks' levels side by side: the same values as one single-threaded `encode_forward`
        let (rows, f, od) = (pts.len() / group.max(1), layout.features, layout.out_dim());
        let cr = rows.div_ceil(4 * rayon::current_num_threads()).max(1);
        let mut tmp = vec![0.0f32; rows * od];
        super::cpu::encode::encode_forward_par(layout, table, pts, group, aw.map(|a| a.as_slice()), &mut tmp, cr);
        out[..rows * od].par_chunks_mut(rows * f).enumerate().for_each(|(l, o)| {
            for r0 in (0..rows).step_by(cr) {
                let nc = cr.min(rows - r0);
                o[r0 * f..(r0 + nc) * f].copy_from_slice(&tmp[r0 * od + l * nc * f..r0 * od + (l + 1) * nc * f]);
            }
        });
        Ok(())
    }
    fn encode_backward(
        &self,
        layout: &GridLayout,
        pts: &Vec<[f32; 3]>,
        group: usize,
        aw: Option<&Vec<f32>>,
        gout: &Vec<f32>,
        grad: &mut Vec<f32>,
    ) -> Result<(), Self::Error> {
        let part = EncodeBatch { pts, group, aw: aw.map(|a| a.as_slice()), gout };
        super::cpu::encode::encode_backward(layout, &[part], grad);
        Ok(())
    }
    fn encode_backward_points(
        &self,
        layout: &GridLayout,
        table: &Vec<f32>,
        pts: &Vec<[f32; 3]>,
        group: usize,
        aw: Option<&Vec<f32>>,
        gout: &Vec<f32>,
        gpts: &mut Vec<[f32; 3]>,
        gaw: Option<&mut Vec<f32>>,
    ) -> Result<(), Self::Error> {
        gpts.iter_mut().for_each(|g| *g = [0.0; 3]);
        let gaw = gaw.map(|g| {
            g.iter_mut().for_each(|v| *v = 0.0);
            g.as_mut_slice()
        });
        super::cpu::encode::encode_backward_points(
            layout,
            table,
            pts,
            group,
            aw.map(|a| a.as_slice()),
            gout,
            gpts,
            gaw,
        );
        Ok(())
    }
    fn mlp_forward(
        &self,
        mlp: &MlpLayout,
        params: &Vec<f32>,
        x: &Vec<f32>,
        rows: usize,
        acts: &mut Vec<f32>,
    ) -> Result<usize, Self::Error> {
        Ok(mlp_forward_blocks(mlp, params, x, rows, acts))
    }
    fn mlp_backward(
        &self,
        mlp: &MlpLayout,
        params: &Vec<f32>,
        x: &Vec<f32>,
        rows: usize,
        acts: &Vec<f32>,
        gout: &Vec<f32>,
        grad: &mut Vec<f32>,
        gx: Option<(&mut Vec<f32>, usize)>,
        scratch: &mut Vec<f32>,
    ) -> Result<(), Self::Error> {
        mlp_backward_blocks(mlp, params, x, rows, acts, gout, grad, gx.map(|(g, c)| (g.as_mut_slice(), c)), scratch);
        Ok(())
    }
    fn composite_forward(
        &self,
        rays: usize,
        n: usize,
        t: &Vec<f32>,
        sigma: &Vec<f32>,
        rgb: Option<&Vec<f32>>,
        bg: [f32; 3],
        w: &mut Vec<f32>,
        out: &mut Vec<f32>,
    ) -> Result<(), Self::Error> {
        // rays in parallel: each ray's loop is the kernel's, so the result does not depend on the threads
        w[..rays * n].par_chunks_mut(n).zip(out[..rays * RAY_OUT].par_chunks_mut(RAY_OUT)).enumerate().for_each(
            |(r, (wr, or))| {
                let c = rgb.map(|c| &c[r * n * 3..(r + 1) * n * 3]);
                let o = composite_forward(&t[r * (n + 1)..(r + 1) * (n + 1)], &sigma[r * n..(r + 1) * n], c, bg, wr);
                or.copy_from_slice(&[o.rgb[0], o.rgb[1], o.rgb[2], o.acc, o.expected, o.median, 0.0, 0.0]);
            },
        );
        Ok(())
    }
    fn composite_backward(
        &self,
        rays: usize,
        n: usize,
        t: &Vec<f32>,
        sigma: &Vec<f32>,
        rgb: Option<&Vec<f32>>,
        bg: [f32; 3],
        w: &Vec<f32>,
        g_rgb: &Vec<f32>,
        g_w: Option<&Vec<f32>>,
        g_sigma: &mut Vec<f32>,
        g_c: Option<&mut Vec<f32>>,
    ) -> Result<(), Self::Error> {
        let one = |r: usize, gs: &mut [f32], gc: Option<&mut [f32]>| {
            composite_backward(
                &t[r * (n + 1)..(r + 1) * (n + 1)],
                &sigma[r * n..(r + 1) * n],
                rgb.map(|c| &c[r * n * 3..(r + 1) * n * 3]),
                bg,
                &w[r * n..(r + 1) * n],
                [g_rgb[r * 3], g_rgb[r * 3 + 1], g_rgb[r * 3 + 2]],
                g_w.map(|g| &g[r * n..(r + 1) * n]),
                gs,
                gc,
            )
        };
        let gs = g_sigma[..rays * n].par_chunks_mut(n).enumerate();
        match g_c {
            Some(gc) => gs.zip(gc[..rays * n * 3].par_chunks_mut(n * 3)).for_each(|((r, s), c)| one(r, s, Some(c))),
            None => gs.for_each(|(r, s)| one(r, s, None)),
        }
        Ok(())
    }
    fn sample_intervals(
        &self,
        rays: usize,
        m: usize,
        n: usize,
        s: &Vec<f32>,
        w: &Vec<f32>,
        anneal: f32,
        jitter: &Vec<f32>,
        out: &mut Vec<f32>,
    ) -> Result<(), Self::Error> {
        out[..rays * (n + 1)].par_chunks_mut(n + 1).enumerate().for_each_init(
            || vec![0.0f32; 2 * (m + 1) + n],
            |tmp, (r, o)| {
                let (sr, wr) = (&s[r * (m + 1)..(r + 1) * (m + 1)], &w[r * m..(r + 1) * m]);
                sample_intervals(sr, wr, anneal, n, jitter[r], o, tmp);
            },
        );
        Ok(())
    }
    fn rgb_losses(
        &self,
        rays: usize,
        pred: &Vec<f32>,
        target: &Vec<f32>,
        eps: f32,
        scale: f32,
        g: &mut Vec<f32>,
        loss: &mut Vec<f32>,
    ) -> Result<(), Self::Error> {
        for r in 0..rays {
            let p = [pred[r * 3], pred[r * 3 + 1], pred[r * 3 + 2]];
            let t = [target[r * 3], target[r * 3 + 1], target[r * 3 + 2]];
            let mut gr = [0.0f32; 3];
            loss[r * 2] = charbonnier(p, t, eps, scale, &mut gr);
            g[r * 3..r * 3 + 3].copy_from_slice(&gr);
            loss[r * 2 + 1] = squared(p, t, 1.0, &mut gr);
        }
        Ok(())
    }
    fn distortion(
        &self,
        rays: usize,
        n: usize,
        s: &Vec<f32>,
        w: &Vec<f32>,
        scale: f32,
        g: &mut Vec<f32>,
        loss: &mut Vec<f32>,
    ) -> Result<(), Self::Error> {
        g[..rays * n].par_chunks_mut(n).zip(loss[..rays].par_iter_mut()).enumerate().for_each(|(r, (gr, l))| {
            *l = distortion(&s[r * (n + 1)..(r + 1) * (n + 1)], &w[r * n..(r + 1) * n], scale, gr);
        });
        Ok(())
    }
    fn interlevel(
        &self,
        rays: usize,
        n: usize,
        m: usize,
        s_nerf: &Vec<f32>,
        w_nerf: &Vec<f32>,
        s_prop: &Vec<f32>,
        w_prop: &Vec<f32>,
        radius: f32,
        eps: f32,
        scale: f32,
        g: &mut Vec<f32>,
        loss: &mut Vec<f32>,
    ) -> Result<(), Self::Error> {
        g[..rays * m].par_chunks_mut(m).zip(loss[..rays].par_iter_mut()).enumerate().for_each_init(
            || vec![0.0f32; 2 * (n + 1)],
            |tmp, (r, (gr, l))| {
                *l = interlevel(
                    &s_nerf[r * (n + 1)..(r + 1) * (n + 1)],
                    &w_nerf[r * n..(r + 1) * n],
                    &s_prop[r * (m + 1)..(r + 1) * (m + 1)],
                    &w_prop[r * m..(r + 1) * m],
                    radius,
                    eps,
                    scale,
                    gr,
                    tmp,
                );
            },
        );
        Ok(())
    }
    fn adam_step(
        &self,
        params: &mut Vec<f32>,
        grad: &mut Vec<f32>,
        m: &mut Vec<f32>,
        v: &mut Vec<f32>,
        step: u64,
        lr: f64,
        h: &AdamHyper,
        segments: &[Segment],
    ) -> Result<(), Self::Error> {
        super::cpu::adam::adam_step(params, grad, m, v, step, lr, h, segments);
        Ok(())
    }
}

impl Backend for Gpu {
    type Buffer<T: Pod> = DeviceBuffer<T>;
    type Error = GpuError;

    fn name(&self) -> String {
        format!("gpu {} ({:?})", self.info.name, self.info.backend)
    }
    fn upload<T: Pod>(&self, name: &str, data: &[T]) -> Result<DeviceBuffer<T>, GpuError> {
        Gpu::upload(self, name, data)
    }
    fn zeros<T: Pod>(&self, name: &str, len: usize) -> Result<DeviceBuffer<T>, GpuError> {
        Gpu::zeros(self, name, len)
    }
    fn write<T: Pod>(&self, buf: &mut DeviceBuffer<T>, data: &[T]) -> Result<(), GpuError> {
        Gpu::write(self, buf, data)
    }
    fn read<T: Pod>(&self, buf: &DeviceBuffer<T>) -> Result<Vec<T>, GpuError> {
        Gpu::read(self, buf)
    }
    fn encode_forward(
        &self,
        layout: &GridLayout,
        table: &DeviceBuffer<f32>,
        pts: &DeviceBuffer<[f32; 3]>,
        group: usize,
        aw: Option<&DeviceBuffer<f32>>,
        out: &mut DeviceBuffer<f32>,
    ) -> Result<(), GpuError> {
        gpu::encode::encode_forward(self, layout, table, pts, group, aw, out)
    }
    fn encode_backward(
        &self,
        layout: &GridLayout,
        pts: &DeviceBuffer<[f32; 3]>,
        group: usize,
        aw: Option<&DeviceBuffer<f32>>,
        gout: &DeviceBuffer<f32>,
        grad: &mut DeviceBuffer<f32>,
    ) -> Result<(), GpuError> {
        gpu::encode::encode_backward(self, layout, pts, group, aw, gout, grad, gpu::encode::Scatter::auto(self))
    }
    fn encode_backward_points(
        &self,
        layout: &GridLayout,
        table: &DeviceBuffer<f32>,
        pts: &DeviceBuffer<[f32; 3]>,
        group: usize,
        aw: Option<&DeviceBuffer<f32>>,
        gout: &DeviceBuffer<f32>,
        gpts: &mut DeviceBuffer<[f32; 3]>,
        gaw: Option<&mut DeviceBuffer<f32>>,
    ) -> Result<(), GpuError> {
        gpu::encode::encode_backward_points(self, layout, table, pts, group, aw, gout, gpts, gaw.map(|g| &*g))
    }
    fn mlp_forward(
        &self,
        mlp: &MlpLayout,
        params: &DeviceBuffer<f32>,
        x: &DeviceBuffer<f32>,
        rows: usize,
        acts: &mut DeviceBuffer<f32>,
    ) -> Result<usize, GpuError> {
        gpu::mlp::mlp_forward(self, mlp, params, x, rows, acts)
    }
    fn mlp_backward(
        &self,
        mlp: &MlpLayout,
        params: &DeviceBuffer<f32>,
        x: &DeviceBuffer<f32>,
        rows: usize,
        acts: &DeviceBuffer<f32>,
        gout: &DeviceBuffer<f32>,
        grad: &mut DeviceBuffer<f32>,
        gx: Option<(&mut DeviceBuffer<f32>, usize)>,
        scratch: &mut DeviceBuffer<f32>,
    ) -> Result<(), GpuError> {
        gpu::mlp::mlp_backward(self, mlp, params, x, rows, acts, gout, grad, gx.map(|(g, c)| (&*g, c)), scratch)
    }
    fn composite_forward(
        &self,
        rays: usize,
        n: usize,
        t: &DeviceBuffer<f32>,
        sigma: &DeviceBuffer<f32>,
        rgb: Option<&DeviceBuffer<f32>>,
        bg: [f32; 3],
        w: &mut DeviceBuffer<f32>,
        out: &mut DeviceBuffer<f32>,
    ) -> Result<(), GpuError> {
        gpu::composite::composite_forward(self, rays, n, t, sigma, rgb, bg, w, out)
    }
    fn composite_backward(
        &self,
        rays: usize,
        n: usize,
        t: &DeviceBuffer<f32>,
        sigma: &DeviceBuffer<f32>,
        rgb: Option<&DeviceBuffer<f32>>,
        bg: [f32; 3],
        w: &DeviceBuffer<f32>,
        g_rgb: &DeviceBuffer<f32>,
        g_w: Option<&DeviceBuffer<f32>>,
        g_sigma: &mut DeviceBuffer<f32>,
        g_c: Option<&mut DeviceBuffer<f32>>,
    ) -> Result<(), GpuError> {
        gpu::composite::composite_backward(self, rays, n, t, sigma, rgb, bg, w, g_rgb, g_w, g_sigma, g_c.map(|g| &*g))
    }
    fn sample_intervals(
        &self,
        rays: usize,
        m: usize,
        n: usize,
        s: &DeviceBuffer<f32>,
        w: &DeviceBuffer<f32>,
        anneal: f32,
        jitter: &DeviceBuffer<f32>,
        out: &mut DeviceBuffer<f32>,
    ) -> Result<(), GpuError> {
        gpu::resample::sample_intervals(self, rays, m, n, s, w, anneal, jitter, out)
    }
    fn rgb_losses(
        &self,
        rays: usize,
        pred: &DeviceBuffer<f32>,
        target: &DeviceBuffer<f32>,
        eps: f32,
        scale: f32,
        g: &mut DeviceBuffer<f32>,
        loss: &mut DeviceBuffer<f32>,
    ) -> Result<(), GpuError> {
        gpu::losses::rgb_losses(self, rays, pred, target, eps, scale, g, loss)
    }
    fn distortion(
        &self,
        rays: usize,
        n: usize,
        s: &DeviceBuffer<f32>,
        w: &DeviceBuffer<f32>,
        scale: f32,
        g: &mut DeviceBuffer<f32>,
        loss: &mut DeviceBuffer<f32>,
    ) -> Result<(), GpuError> {
        gpu::losses::distortion(self, rays, n, s, w, scale, g, loss)
    }
    fn interlevel(
        &self,
        rays: usize,
        n: usize,
        m: usize,
        s_nerf: &DeviceBuffer<f32>,
        w_nerf: &DeviceBuffer<f32>,
        s_prop: &DeviceBuffer<f32>,
        w_prop: &DeviceBuffer<f32>,
        radius: f32,
        eps: f32,
        scale: f32,
        g: &mut DeviceBuffer<f32>,
        loss: &mut DeviceBuffer<f32>,
    ) -> Result<(), GpuError> {
        gpu::losses::interlevel(self, rays, n, m, s_nerf, w_nerf, s_prop, w_prop, radius, eps, scale, g, loss)
    }
    fn adam_step(
        &self,
        params: &mut DeviceBuffer<f32>,
        grad: &mut DeviceBuffer<f32>,
        m: &mut DeviceBuffer<f32>,
        v: &mut DeviceBuffer<f32>,
        step: u64,
        lr: f64,
        h: &AdamHyper,
        segments: &[Segment],
    ) -> Result<(), GpuError> {
        gpu::adam::adam_step(self, params, grad, m, v, step, lr, h, segments)
    }
}
