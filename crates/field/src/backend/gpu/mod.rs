//! The GPU backend: the kernels of [`super::cpu`] as WGSL compute shaders run through wgpu (Vulkan).
//!
//! Layout: `gpu/` mirrors `cpu/` one to one. For a CPU kernel `cpu/K.rs` the GPU twin is `gpu/K.rs` (host side:
//! pipelines, bindings, dispatch) next to its shaders `gpu/K*.wgsl`; shared WGSL pieces (the hash-grid cell
//! lookup, the two scatter-add forms) are separate files concatenated in front of a kernel's source. Each
//! kernel is tested against its CPU twin on random inputs in `crates/field/tests/gpu_kernels.rs`.
//!
//! This module holds what every kernel needs: the one shared device of the process ([`gpu`]), typed device
//! buffers ([`DeviceBuffer`]) whose sizes are checked against the adapter's limits before anything is
//! allocated, error scopes around every `create_*` (a wgpu validation error outside a scope would panic),
//! and readback.

pub mod adam;
pub mod composite;
pub mod encode;
pub mod losses;
pub mod mlp;
pub mod resample;
pub mod select;

use std::collections::HashMap;
use std::marker::PhantomData;
use std::sync::{Mutex, OnceLock};

/// Invocations per workgroup of every 1-D kernel (the `@workgroup_size` of the shaders).
pub const WORKGROUP: u32 = 256;

/// What can go wrong on the GPU backend; every message names the adapter, buffer or kernel concerned.
#[derive(Clone, Debug, thiserror::Error)]
pub enum GpuError {
    /// No Vulkan adapter (no GPU and no software Vulkan driver, or no Vulkan loader).
    #[error("no GPU adapter found (Vulkan backend): {0}")]
    NoAdapter(String),
    /// The adapter was found but refused a device.
    #[error("GPU adapter {adapter}: requesting a device failed: {msg}")]
    Device {
        /// The adapter's name.
        adapter: String,
        /// wgpu's message.
        msg: String,
    },
    /// A buffer larger than the adapter allows; refused before allocating.
    #[error(
        "GPU buffer `{name}`: {bytes} bytes ({mib:.1} MiB) exceeds the adapter's {limit_name} of {limit} bytes \
         ({limit_mib:.1} MiB) on {adapter}",
        mib = *bytes as f64 / 1048576.0,
        limit_mib = *limit as f64 / 1048576.0
    )]
    TooLarge {
        /// The buffer's name.
        name: String,
        /// Its size in bytes.
        bytes: u64,
        /// Which limit it exceeds.
        limit_name: &'static str,
        /// The limit in bytes.
        limit: u64,
        /// The adapter's name.
        adapter: String,
    },
    /// A wgpu validation, out-of-memory or internal error captured by an error scope.
    #[error("GPU {what}: {msg}")]
    Wgpu {
        /// What was being created or run.
        what: String,
        /// wgpu's message.
        msg: String,
    },
    /// Bad arguments to a kernel (sizes that do not match its layout).
    #[error("GPU kernel {kernel}: {msg}")]
    Args {
        /// The kernel.
        kernel: &'static str,
        /// What is wrong.
        msg: String,
    },
}

/// The process's GPU: one device and queue, the adapter's description, its limits and the features enabled.
pub struct Gpu {
    /// The device.
    pub device: wgpu::Device,
    /// Its queue.
    pub queue: wgpu::Queue,
    /// The adapter's description (name, backend, device type, driver).
    pub info: wgpu::AdapterInfo,
    /// The limits the device was created with (the adapter's own).
    pub limits: wgpu::Limits,
    /// The features enabled on the device (those wanted that the adapter offers).
    pub features: wgpu::Features,
    /// Compiled pipelines by kernel name (each built once per process).
    pipelines: Mutex<HashMap<&'static str, wgpu::ComputePipeline>>,
}

/// Features the kernels use when the adapter offers them (never required).
const WANTED_FEATURES: wgpu::Features = wgpu::Features::SHADER_FLOAT32_ATOMIC;

static GPU: OnceLock<Result<Gpu, GpuError>> = OnceLock::new();

/// The shared device of the process, created on first use: the Vulkan adapter wgpu prefers (high
/// performance), with the adapter's limits and only the wanted features it offers. The adapter's name goes to
/// the log. The result (also a failure) is kept for the life of the process.
pub fn gpu() -> Result<&'static Gpu, GpuError> {
    GPU.get_or_init(acquire).as_ref().map_err(Clone::clone)
}

/// Whether the GPU tests must find an adapter: `CI` set (non-empty, not `0` / `false`) or
/// `NEVSTEREO_REQUIRE_GPU=1`. Without it they skip, saying so.
pub fn gpu_required() -> bool {
    let ci = std::env::var("CI").is_ok_and(|v| !v.is_empty() && v != "0" && !v.eq_ignore_ascii_case("false"));
    ci || std::env::var("NEVSTEREO_REQUIRE_GPU").is_ok_and(|v| v == "1")
}

/// The shared device for a test: `Some` when there is one; `None` (after printing why the test `name` is
/// skipped) when there is none and [`gpu_required`] is false; a panic naming the cause when it is true.
pub fn gpu_for_test(name: &str) -> Option<&'static Gpu> {
    match gpu() {
        Ok(g) => Some(g),
        Err(e) if gpu_required() => panic!("{name}: a GPU adapter is required (CI or NEVSTEREO_REQUIRE_GPU=1): {e}"),
        Err(e) => {
            eprintln!("{name}: skipped: {e} (set NEVSTEREO_REQUIRE_GPU=1 to make this a failure)");
            None
        }
    }
}

fn acquire() -> Result<Gpu, GpuError> {
    let mut desc = wgpu::InstanceDescriptor::new_without_display_handle();
    desc.backends = wgpu::Backends::VULKAN;
    let instance = wgpu::Instance::new(desc);
    let opts = wgpu::RequestAdapterOptions {
        power_preference: wgpu::PowerPreference::HighPerformance,
        force_fallback_adapter: false,
        ..Default::default()
    };
    // hardware before software: the best-ranked adapter found, else wgpu's own pick (its error names the cause)
    let mut all = pollster::block_on(instance.enumerate_adapters(wgpu::Backends::VULKAN));
    all.sort_by_key(|a| select::rank(a.get_info().device_type));
    let adapter = match all.into_iter().next() {
        Some(a) => a,
        None => pollster::block_on(instance.request_adapter(&opts)).map_err(|e| GpuError::NoAdapter(e.to_string()))?,
    };
    let info = adapter.get_info();
    let limits = adapter.limits();
    let features = adapter.features() & WANTED_FEATURES;
    let dd = wgpu::DeviceDescriptor {
        label: Some("nevstereo-field"),
        required_features: features,
        required_limits: limits.clone(),
        ..Default::default()
    };
    let (device, queue) = pollster::block_on(adapter.request_device(&dd))
        .map_err(|e| GpuError::Device { adapter: info.name.clone(), msg: e.to_string() })?;
    let name = info.name.clone();
    device.set_device_lost_callback(move |reason, msg| {
        tracing::error!("GPU device lost on {name}: {reason:?}: {msg}");
    });
    tracing::info!(
        "GPU backend: adapter {} ({:?}, {:?}, driver {} {}); float atomics {}",
        info.name,
        info.backend,
        info.device_type,
        info.driver,
        info.driver_info,
        if features.contains(wgpu::Features::SHADER_FLOAT32_ATOMIC) { "native" } else { "by CAS loop" }
    );
    Ok(Gpu { device, queue, info, limits, features, pipelines: Mutex::new(HashMap::new()) })
}

/// A kernel's argument check: `b` holds at least `need` elements (else an error naming the kernel and the buffer).
pub(crate) fn check<T>(kernel: &'static str, b: &DeviceBuffer<T>, need: usize) -> Result<(), GpuError> {
    if b.len < need {
        return Err(GpuError::Args { kernel, msg: format!("`{}` holds {} values, needs {need}", b.name, b.len) });
    }
    Ok(())
}

/// A typed storage buffer on the device: `len` elements of `T`.
pub struct DeviceBuffer<T> {
    /// The wgpu buffer (storage, copy source and destination).
    pub buf: wgpu::Buffer,
    /// Number of elements.
    pub len: usize,
    /// The name used in error messages.
    pub name: String,
    _t: PhantomData<T>,
}

impl<T> DeviceBuffer<T> {
    /// Size in bytes (at least 4: an empty buffer holds one padding element, as bindings may not be empty).
    pub fn bytes(&self) -> u64 {
        self.buf.size()
    }
}

impl Gpu {
    /// Whether the device has native `atomic<f32>` adds.
    pub fn has_float_atomics(&self) -> bool {
        self.features.contains(wgpu::Features::SHADER_FLOAT32_ATOMIC)
    }

    /// Refuses a buffer of `bytes` that the adapter cannot allocate or bind whole, naming it and the limit.
    pub fn check_size(&self, name: &str, bytes: u64) -> Result<(), GpuError> {
        let too = |limit_name, limit| GpuError::TooLarge {
            name: name.to_string(),
            bytes,
            limit_name,
            limit,
            adapter: self.info.name.clone(),
        };
        if bytes > self.limits.max_buffer_size {
            return Err(too("max_buffer_size", self.limits.max_buffer_size));
        }
        if bytes > self.limits.max_storage_buffer_binding_size {
            return Err(too("max_storage_buffer_binding_size", self.limits.max_storage_buffer_binding_size));
        }
        Ok(())
    }

    /// Runs `f` inside validation, out-of-memory and internal error scopes; any captured error becomes
    /// [`GpuError::Wgpu`] naming `what`.
    pub fn scoped<T>(&self, what: &str, f: impl FnOnce() -> T) -> Result<T, GpuError> {
        match self.scoped_keep(what, f) {
            (_, Some(e)) => Err(e),
            (out, None) => Ok(out),
        }
    }

    /// [`Gpu::scoped`] that also returns what `f` made when an error was captured.
    fn scoped_keep<T>(&self, what: &str, f: impl FnOnce() -> T) -> (T, Option<GpuError>) {
        let internal = self.device.push_error_scope(wgpu::ErrorFilter::Internal);
        let oom = self.device.push_error_scope(wgpu::ErrorFilter::OutOfMemory);
        let validation = self.device.push_error_scope(wgpu::ErrorFilter::Validation);
        let out = f();
        let v = pollster::block_on(validation.pop());
        let o = pollster::block_on(oom.pop());
        let i = pollster::block_on(internal.pop());
        (out, v.or(o).or(i).map(|e| GpuError::Wgpu { what: what.to_string(), msg: e.to_string() }))
    }

    fn storage<T>(&self, name: &str, len: usize, data: Option<&[u8]>) -> Result<DeviceBuffer<T>, GpuError> {
        let bytes = (len.max(1) * std::mem::size_of::<T>()) as u64;
        let bytes = bytes.next_multiple_of(wgpu::COPY_BUFFER_ALIGNMENT);
        self.check_size(name, bytes)?;
        let buf = self.scoped(&format!("creating buffer `{name}` ({bytes} bytes)"), || {
            self.device.create_buffer(&wgpu::BufferDescriptor {
                label: Some(name),
                size: bytes,
                usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            })
        })?;
        if let Some(d) = data
            && !d.is_empty()
        {
            self.queue.write_buffer(&buf, 0, d);
        }
        Ok(DeviceBuffer { buf, len, name: name.to_string(), _t: PhantomData })
    }

    /// A device buffer holding a copy of `data`.
    pub fn upload<T: bytemuck::Pod>(&self, name: &str, data: &[T]) -> Result<DeviceBuffer<T>, GpuError> {
        self.storage(name, data.len(), Some(bytemuck::cast_slice(data)))
    }

    /// A device buffer of `len` zeros.
    pub fn zeros<T: bytemuck::Pod>(&self, name: &str, len: usize) -> Result<DeviceBuffer<T>, GpuError> {
        self.storage(name, len, None)
    }

    /// Overwrites `buf` with `data` (same length).
    pub fn write<T: bytemuck::Pod>(&self, buf: &DeviceBuffer<T>, data: &[T]) -> Result<(), GpuError> {
        if data.len() != buf.len {
            let msg = format!("writing {} elements into `{}` of {}", data.len(), buf.name, buf.len);
            return Err(GpuError::Args { kernel: "write", msg });
        }
        if !data.is_empty() {
            self.queue.write_buffer(&buf.buf, 0, bytemuck::cast_slice(data));
        }
        Ok(())
    }

    /// Copies `buf` back to the host (waits for all submitted work).
    pub fn read<T: bytemuck::Pod>(&self, buf: &DeviceBuffer<T>) -> Result<Vec<T>, GpuError> {
        let bytes = (buf.len * std::mem::size_of::<T>()) as u64;
        if bytes == 0 {
            return Ok(Vec::new());
        }
        let size = bytes.next_multiple_of(wgpu::COPY_BUFFER_ALIGNMENT);
        let what = format!("reading back `{}` ({bytes} bytes)", buf.name);
        let staging = self.scoped(&what, || {
            self.device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("readback"),
                size,
                usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            })
        })?;
        self.scoped(&what, || {
            let mut enc =
                self.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("readback") });
            enc.copy_buffer_to_buffer(&buf.buf, 0, &staging, 0, size);
            self.queue.submit([enc.finish()]);
        })?;
        let (tx, rx) = std::sync::mpsc::channel();
        staging.map_async(wgpu::MapMode::Read, .., move |r| {
            let _ = tx.send(r);
        });
        self.wait(&what)?;
        let mapped = rx.recv().map_err(|e| GpuError::Wgpu { what: what.clone(), msg: e.to_string() })?;
        mapped.map_err(|e| GpuError::Wgpu { what: what.clone(), msg: e.to_string() })?;
        let out = {
            let view =
                staging.get_mapped_range(..).map_err(|e| GpuError::Wgpu { what: what.clone(), msg: e.to_string() })?;
            bytemuck::pod_collect_to_vec::<u8, T>(&view[..bytes as usize])
        };
        staging.unmap();
        Ok(out)
    }

    /// Copies `len` elements of `src` from `src_at` into `dst` at `dst_at` (submitted; ordered before later work).
    pub fn copy<T: bytemuck::Pod>(
        &self,
        src: &DeviceBuffer<T>,
        src_at: usize,
        dst: &DeviceBuffer<T>,
        dst_at: usize,
        len: usize,
    ) -> Result<(), GpuError> {
        let sz = std::mem::size_of::<T>();
        if src_at + len > src.len || dst_at + len > dst.len {
            let msg = format!("{len} elements from `{}` [{src_at}..] into `{}` [{dst_at}..]", src.name, dst.name);
            return Err(GpuError::Args { kernel: "copy", msg });
        }
        if len == 0 {
            return Ok(());
        }
        self.scoped(&format!("copying `{}` into `{}`", src.name, dst.name), || {
            let mut enc = self.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("copy") });
            enc.copy_buffer_to_buffer(
                &src.buf,
                (src_at * sz) as u64,
                &dst.buf,
                (dst_at * sz) as u64,
                (len * sz) as u64,
            );
            self.queue.submit([enc.finish()]);
        })
    }

    /// Waits until all submitted work is done.
    pub fn wait(&self, what: &str) -> Result<(), GpuError> {
        self.device
            .poll(wgpu::PollType::wait_indefinitely())
            .map(|_| ())
            .map_err(|e| GpuError::Wgpu { what: what.to_string(), msg: e.to_string() })
    }

    /// Compiles `source` and builds the compute pipeline of its entry point `entry` (auto layout).
    /// A shader error names the line and column of each compiler message.
    pub fn pipeline(&self, label: &str, source: &str, entry: &str) -> Result<wgpu::ComputePipeline, GpuError> {
        let what = format!("compiling shader {label}");
        let (module, err) = self.scoped_keep(&what, || {
            self.device.create_shader_module(wgpu::ShaderModuleDescriptor {
                label: Some(label),
                source: wgpu::ShaderSource::Wgsl(source.into()),
            })
        });
        if let Some(mut e) = err {
            if let GpuError::Wgpu { msg, .. } = &mut e {
                for m in pollster::block_on(module.get_compilation_info()).messages {
                    let at =
                        m.location.map(|l| format!("line {}:{}: ", l.line_number, l.line_position)).unwrap_or_default();
                    msg.push_str(&format!("\n  {:?}: {at}{}", m.message_type, m.message));
                }
            }
            return Err(e);
        }
        self.scoped(&format!("creating pipeline {label}"), || {
            self.device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                label: Some(label),
                layout: None,
                module: &module,
                entry_point: Some(entry),
                compilation_options: Default::default(),
                cache: None,
            })
        })
    }

    /// The pipeline of kernel `name` (entry point `main` of `source()`), compiled on first use and kept.
    pub fn kernel(
        &self,
        name: &'static str,
        source: impl FnOnce() -> String,
    ) -> Result<wgpu::ComputePipeline, GpuError> {
        let mut map = self.pipelines.lock().unwrap_or_else(|e| e.into_inner());
        if let Some(p) = map.get(name) {
            return Ok(p.clone());
        }
        let p = self.pipeline(name, &source(), "main")?;
        map.insert(name, p.clone());
        Ok(p)
    }

    /// The workgroup grid for `n` invocations of [`WORKGROUP`]: `(x, y)` with `x` within the adapter's
    /// per-dimension limit. Shaders compute the linear index as `gid.x + gid.y * num_workgroups.x * WORKGROUP`.
    pub fn grid(&self, n: usize) -> Result<(u32, u32), GpuError> {
        let groups = n.div_ceil(WORKGROUP as usize).max(1);
        let maxd = self.limits.max_compute_workgroups_per_dimension.max(1) as usize;
        let (x, y) = if groups <= maxd { (groups, 1) } else { (maxd, groups.div_ceil(maxd)) };
        if y > maxd || n > u32::MAX as usize {
            let msg = format!("{n} invocations exceed the adapter's grid ({maxd} x {maxd} workgroups)");
            return Err(GpuError::Args { kernel: "dispatch", msg });
        }
        Ok((x as u32, y as u32))
    }

    /// One dispatch of `pipeline` over `n` invocations: binding 0 is a uniform holding `uniform`, bindings
    /// 1.. are `buffers` in order. Submits and waits.
    pub fn dispatch(
        &self,
        label: &str,
        pipeline: &wgpu::ComputePipeline,
        uniform: &[u8],
        buffers: &[&wgpu::Buffer],
        n: usize,
    ) -> Result<(), GpuError> {
        let (x, y) = self.grid(n)?;
        let what = format!("dispatching {label} ({n} invocations)");
        self.scoped(&what, || {
            let ubuf = self.device.create_buffer(&wgpu::BufferDescriptor {
                label: Some(label),
                size: (uniform.len() as u64).next_multiple_of(16),
                usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            });
            self.queue.write_buffer(&ubuf, 0, uniform);
            let mut entries = vec![wgpu::BindGroupEntry { binding: 0, resource: ubuf.as_entire_binding() }];
            for (i, b) in buffers.iter().enumerate() {
                entries.push(wgpu::BindGroupEntry { binding: i as u32 + 1, resource: b.as_entire_binding() });
            }
            let bg = self.device.create_bind_group(&wgpu::BindGroupDescriptor {
                label: Some(label),
                layout: &pipeline.get_bind_group_layout(0),
                entries: &entries,
            });
            let mut enc = self.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some(label) });
            {
                let mut pass =
                    enc.begin_compute_pass(&wgpu::ComputePassDescriptor { label: Some(label), timestamp_writes: None });
                pass.set_pipeline(pipeline);
                pass.set_bind_group(0, &bg, &[]);
                pass.dispatch_workgroups(x, y, 1);
            }
            self.queue.submit([enc.finish()]);
        })?;
        self.wait(&what)
    }
}
