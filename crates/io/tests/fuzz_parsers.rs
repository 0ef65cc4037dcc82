//! A bounded, deterministic mutation fuzzer over every parser of nevstereo-io: COLMAP text (cameras, images,
//! points3D) and binary, transforms.json, PLY (ASCII and binary), PFM, NPY, EXR and 16-bit PNG depth.
//!
//! Seeds are small files written by the crate's own writers, plus small real files from `../shared/data`
//! when it is there. Each seed is mutated by a seeded xorshift generator: truncation at every length (files up
//! to 2 KiB) or at 256 evenly spaced lengths, bit flips, byte insertions and overwrites, tokens spliced into text
//! (`-1`, `nan`, `1e400`, huge integers), and huge length fields written over aligned words. Every case must
//! return `Ok` or `Err`: panics are caught and counted (the count must be 0), and a global allocator records
//! the largest single allocation, which must stay far below what a claimed size could ask for. The number of
//! cases per parser is printed (`cargo test --release -p nevstereo-io --test fuzz_parsers -- --nocapture`).

mod common;

use nevstereo_geom::Image;
use nevstereo_io::{Mesh, colmap, image_io, ply, transforms};
use std::alloc::{GlobalAlloc, Layout, System};
use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};

/// The largest single allocation of the process.
static LARGEST: AtomicUsize = AtomicUsize::new(0);

/// The system allocator, recording the largest request.
struct Recording;

// SAFETY: every call is forwarded unchanged to the system allocator, which upholds GlobalAlloc's contract;
// the only addition is an atomic maximum of the requested size.
unsafe impl GlobalAlloc for Recording {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        LARGEST.fetch_max(layout.size(), Ordering::Relaxed);
        // SAFETY: forwarded with the caller's layout.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` came from `System.alloc` with this layout.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        LARGEST.fetch_max(layout.size(), Ordering::Relaxed);
        // SAFETY: forwarded with the caller's layout.
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        LARGEST.fetch_max(new_size, Ordering::Relaxed);
        // SAFETY: `ptr` came from this allocator with `layout`; forwarded unchanged.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static ALLOC: Recording = Recording;

/// The largest allocation any case may make: no seed is over 200 KiB, so 256 MiB is a claimed size believed.
const MAX_ALLOC: usize = 256 << 20;

/// xorshift64*.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n.max(1) as u64) as usize
    }
}

const TOKENS: [&[u8]; 10] =
    [b"-1", b"nan", b"inf", b"1e400", b"99999999999999999999", b"0", b"\n", b" ", b"-0.0", b"4294967296"];
const WORDS: [u64; 6] = [u64::MAX, 0x7FFF_FFFF, 0xFFFF_FFFF, 1 << 40, 0x8000_0000_0000_0000, 0];

/// The mutations of one seed: the seed itself, its truncations, then `n` random edits.
fn mutations(seed: &[u8], n: usize, rng: &mut Rng) -> Vec<Vec<u8>> {
    let mut out = vec![seed.to_vec()];
    let len = seed.len();
    let cuts: Vec<usize> = if len <= 2048 { (0..len).collect() } else { (0..256).map(|i| i * len / 256).collect() };
    out.extend(cuts.into_iter().map(|c| seed[..c].to_vec()));
    for _ in 0..n {
        let mut m = seed.to_vec();
        for _ in 0..1 + rng.below(3) {
            if m.is_empty() {
                break;
            }
            let at = rng.below(m.len());
            match rng.below(6) {
                0 => m[at] ^= 1 << rng.below(8),
                1 => m.insert(at, rng.next() as u8),
                2 => m[at] = [0x00, 0xFF, 0x7F, 0x80, b'-', b'9'][rng.below(6)],
                3 => {
                    let t = TOKENS[rng.below(TOKENS.len())];
                    let end = (at + rng.below(4)).min(m.len());
                    m.splice(at..end, t.iter().copied());
                }
                4 => {
                    let w = WORDS[rng.below(WORDS.len())].to_le_bytes();
                    let size = if rng.below(2) == 0 { 4 } else { 8 };
                    let at = at / size * size;
                    for (k, b) in w[..size].iter().enumerate() {
                        if let Some(x) = m.get_mut(at + k) {
                            *x = *b;
                        }
                    }
                }
                _ => {
                    let end = (at + 1 + rng.below(16)).min(m.len());
                    m.drain(at..end);
                }
            }
        }
        out.push(m);
    }
    out
}

/// Tallies of one parser.
#[derive(Default)]
struct Tally {
    cases: usize,
    ok: usize,
    panics: Vec<String>,
    seconds: f64,
}

/// Runs `parse` on every mutation of `seed`, written to `file` (the other files of its folder stay as seeded).
fn fuzz_file<T>(
    tally: &mut Tally,
    file: &Path,
    seed: &[u8],
    n: usize,
    rng: &mut Rng,
    parse: &dyn Fn() -> nevstereo_io::Result<T>,
) {
    let t0 = std::time::Instant::now();
    for m in mutations(seed, n, rng) {
        std::fs::write(file, &m).unwrap();
        tally.cases += 1;
        match std::panic::catch_unwind(std::panic::AssertUnwindSafe(parse)) {
            Ok(Ok(_)) => tally.ok += 1,
            Ok(Err(_)) => {}
            Err(p) => {
                let msg = p
                    .downcast_ref::<String>()
                    .cloned()
                    .or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()))
                    .unwrap_or_default();
                let keep = file.with_extension(format!("panic{}", tally.panics.len()));
                std::fs::write(&keep, &m).unwrap();
                tally.panics.push(format!("{}: {msg} (case kept at {})", file.display(), keep.display()));
            }
        }
    }
    std::fs::write(file, seed).unwrap();
    tally.seconds += t0.elapsed().as_secs_f64();
}

fn real(rel: &str) -> Option<Vec<u8>> {
    let p = nevstereo_io::shared::shared_dir().join("data").join(rel);
    std::fs::read(p).ok().filter(|b| b.len() <= 200 << 10)
}

fn depth_image(w: u32, h: u32) -> Image<f32> {
    Image::from_vec(w, h, 1, (0..w * h).map(|i| if i % 7 == 0 { 0.0 } else { 0.5 + (i % 13) as f32 * 0.1 }).collect())
        .unwrap()
}

#[test]
fn every_parser_survives_mutated_input() {
    // in memory where there is a tmpfs: the cases are small files written one after another
    let shm = Path::new("/dev/shm");
    let tmp = if shm.is_dir() { tempfile::tempdir_in(shm) } else { tempfile::tempdir() }.unwrap();
    // random edits per seed: fewer on a disk, where a case costs milliseconds instead of microseconds
    let n: usize = if shm.is_dir() { 3000 } else { 500 };
    let t0 = std::time::Instant::now();
    let mut rng = Rng(0x9E37_79B9_7F4A_7C15);
    let mut results: Vec<(&str, Tally)> = vec![];

    // COLMAP text: each of the three files mutated with the other two intact
    {
        let dir = tmp.path().join("colmap_text");
        let scene = common::small_scene(&dir);
        colmap::write_text(&scene, &dir).unwrap();
        let mut t = Tally::default();
        for name in ["cameras.txt", "images.txt", "points3D.txt"] {
            let seed = std::fs::read(dir.join(name)).unwrap();
            fuzz_file(&mut t, &dir.join(name), &seed, n, &mut rng, &|| colmap::read_text(&dir));
        }
        if let Some(real_cams) = real("multiview/lund_door/colmap_ground_truth/cameras.txt") {
            fuzz_file(&mut t, &dir.join("cameras.txt"), &real_cams, n / 3, &mut rng, &|| colmap::read_text(&dir));
        }
        results.push(("COLMAP text", t));
    }
    // COLMAP binary, generated and the real AstroVision model
    {
        let dir = tmp.path().join("colmap_bin");
        let scene = common::small_scene(&dir);
        colmap::write_binary(&scene, &dir).unwrap();
        let mut t = Tally::default();
        for name in ["cameras.bin", "images.bin", "points3D.bin"] {
            let seed = std::fs::read(dir.join(name)).unwrap();
            fuzz_file(&mut t, &dir.join(name), &seed, n, &mut rng, &|| colmap::read_binary(&dir));
        }
        let astro = tmp.path().join("astrovision");
        std::fs::create_dir_all(&astro).unwrap();
        let files: Vec<(&str, Option<Vec<u8>>)> = ["cameras.bin", "images.bin", "points3D.bin"]
            .into_iter()
            .map(|n| (n, real(&format!("formats/astrovision/{n}"))))
            .collect();
        if files.iter().all(|(_, b)| b.is_some()) {
            for (n, b) in &files {
                std::fs::write(astro.join(n), b.as_ref().unwrap()).unwrap();
            }
            for (n, b) in &files {
                fuzz_file(&mut t, &astro.join(n), b.as_ref().unwrap(), 60, &mut rng, &|| colmap::read_binary(&astro));
            }
        }
        results.push(("COLMAP binary", t));
    }
    // transforms.json: generated and Blender's
    {
        let dir = tmp.path().join("transforms");
        let scene = common::small_scene(&dir);
        let file = dir.join("transforms.json");
        for (f, (w, h)) in scene.frames.iter().zip([(64, 48), (80, 60), (64, 48)]) {
            common::write_png(&f.image, w, h);
        }
        transforms::write(&scene, &file).unwrap();
        let seed = std::fs::read(&file).unwrap();
        let mut t = Tally::default();
        fuzz_file(&mut t, &file, &seed, n, &mut rng, &|| transforms::read(&file));
        if let Some(b) = real("formats/blender_lego_tiny/transforms_train.json") {
            fuzz_file(&mut t, &file, &b, n / 3, &mut rng, &|| transforms::read(&file));
        }
        results.push(("transforms.json", t));
    }
    // PLY, ASCII and binary, with colours and normals
    {
        let dir = tmp.path().join("ply");
        std::fs::create_dir_all(&dir).unwrap();
        let v = |x: f32, y: f32, z: f32| nalgebra::Vector3::new(x, y, z);
        let mesh = Mesh {
            vertices: vec![v(0.0, 0.0, 0.0), v(1.0, 0.0, 0.0), v(0.0, 1.0, 0.0), v(0.0, 0.0, 1.0)],
            faces: vec![[0, 1, 2], [0, 1, 3], [1, 2, 3], [0, 2, 3]],
            colors: vec![[10, 20, 30], [40, 50, 60], [70, 80, 90], [100, 110, 120]],
            normals: vec![v(0.0, 0.0, 1.0); 4],
        };
        let mut t = Tally::default();
        for binary in [false, true] {
            let file = dir.join(if binary { "b.ply" } else { "a.ply" });
            ply::write_mesh(&file, &mesh, binary).unwrap();
            let seed = std::fs::read(&file).unwrap();
            fuzz_file(&mut t, &file, &seed, n, &mut rng, &|| ply::read_mesh(&file));
        }
        results.push(("PLY", t));
    }
    // PFM, NPY, EXR, 16-bit PNG depth
    {
        let dir = tmp.path().join("arrays");
        std::fs::create_dir_all(&dir).unwrap();
        let d = depth_image(12, 9);
        let rgb = Image::from_vec(5, 4, 3, (0..60).map(|i| i as f32 / 60.0).collect()).unwrap();
        type Writer<'a> = Box<dyn Fn(&Path) + 'a>;
        let cases: [(&str, &str, Writer); 6] = [
            ("PFM", "d.pfm", Box::new(|p| image_io::write_pfm(p, &d).unwrap())),
            ("PFM", "c.pfm", Box::new(|p| image_io::write_pfm(p, &rgb).unwrap())),
            ("NPY", "d.npy", Box::new(|p| image_io::write_npy(p, &d).unwrap())),
            ("NPY", "c.npy", Box::new(|p| image_io::write_npy(p, &rgb).unwrap())),
            ("EXR", "d.exr", Box::new(|p| image_io::write_depth_exr(p, &d).unwrap())),
            ("PNG16 depth", "d.png", Box::new(|p| image_io::write_depth_png16(p, &d).unwrap())),
        ];
        for (kind, name, write) in cases {
            let file = dir.join(name);
            write(&file);
            let seed = std::fs::read(&file).unwrap();
            let mut t = Tally::default();
            fuzz_file(&mut t, &file, &seed, n, &mut rng, &|| image_io::read_depth(&file, None));
            match results.iter_mut().find(|(k, _)| *k == kind) {
                Some((_, acc)) => {
                    acc.cases += t.cases;
                    acc.ok += t.ok;
                    acc.panics.extend(t.panics);
                    acc.seconds += t.seconds;
                }
                None => results.push((kind, t)),
            }
        }
    }
    let total: usize = results.iter().map(|(_, t)| t.cases).sum();
    let panics: Vec<&String> = results.iter().flat_map(|(_, t)| &t.panics).collect();
    for (k, t) in &results {
        println!(
            "fuzz {k:<16} {:>6} cases, {:>5} parsed Ok, {} panics, {:.1} s",
            t.cases,
            t.ok,
            t.panics.len(),
            t.seconds
        );
    }
    let largest = LARGEST.load(Ordering::Relaxed);
    println!(
        "fuzz total {total} cases, {} panics, largest allocation {:.1} MiB, {:.1} s",
        panics.len(),
        largest as f64 / (1 << 20) as f64,
        t0.elapsed().as_secs_f64()
    );
    assert!(
        panics.is_empty(),
        "{} panics:\n{}",
        panics.len(),
        panics.iter().map(|s| s.as_str()).collect::<Vec<_>>().join("\n")
    );
    assert!(largest < MAX_ALLOC, "a parser allocated {largest} bytes at once");
    // every parser was exercised, and its unmutated seeds parse
    assert_eq!(results.len(), 8, "{:?}", results.iter().map(|r| r.0).collect::<Vec<_>>());
    for (k, t) in &results {
        assert!(t.cases >= 500 && t.ok >= 1, "{k}: {} cases, {} Ok", t.cases, t.ok);
    }
}
