//! Every parser that takes outside input, as one entry point over raw bytes: shared by the
//! bounded randomised pass of the test command (`tests/fuzz.rs`) and the coverage-guided
//! cargo-fuzz targets (`fuzz/`, which include this file). An entry point returns `Ok` when the
//! input was accepted and the error's text when it was refused; the callers check that no
//! input panics and that every refusal is one line.
#![allow(dead_code)]

pub mod modbus;

use std::path::{Path, PathBuf};

use superpose::rng::Rng;

/// Tokens that break parsers more often than random bytes do.
const TOKENS: &[&[u8]] = &[
    b"nan",
    b"inf",
    b"-inf",
    b"-1",
    b"0",
    b"1e400",
    b"-0",
    b"4294967296",
    b"18446744073709551616",
    b"-9223372036854775809",
    b"[]",
    b"{}",
    b"[",
    b"{",
    b"\"",
    b"=",
    b"\n",
    b"\0",
    b"\xff\xfe",
    b"element vertex 4294967295\n",
    b"format binary_big_endian 1.0\n",
    b"property list uchar int",
    b"f 1 2 3\n",
    b"v 1e308 1e308 1e308\n",
    b"facet normal",
    b"endsolid",
    b"null",
    b"true",
];

/// A mutation of `seed`: one to four random edits (bit flips, odd bytes, tokens, inserted,
/// deleted or repeated ranges, truncation), the same for the same `rng` state.
pub fn mutate(rng: &mut Rng, seed: &[u8]) -> Vec<u8> {
    let mut v = seed.to_vec();
    for _ in 0..1 + rng.below(4) {
        let at = rng.below(v.len() + 1);
        match rng.below(8) {
            0 if !v.is_empty() => {
                let i = at.min(v.len() - 1);
                v[i] ^= 1 << rng.below(8);
            }
            1 if !v.is_empty() => {
                let i = at.min(v.len() - 1);
                v[i] = [0u8, 0xff, 0x7f, 0x80, b'-', b'.', b'e'][rng.below(7)];
            }
            2 => {
                let n = 1 + rng.below(8);
                let bytes: Vec<u8> = (0..n).map(|_| rng.below(256) as u8).collect();
                v.splice(at..at, bytes);
            }
            3 => {
                let end = (at + 1 + rng.below(64)).min(v.len());
                v.drain(at.min(end)..end);
            }
            4 => {
                let end = (at + 1 + rng.below(64)).min(v.len());
                let piece = v[at.min(end)..end].to_vec();
                v.splice(at..at, piece);
            }
            5 => v.truncate(at),
            6 => {
                let t = TOKENS[rng.below(TOKENS.len())];
                v.splice(at..at, t.iter().copied());
            }
            _ if v.len() >= 4 => {
                let i = at.min(v.len() - 4);
                let x = [
                    0u32,
                    1,
                    0x7fff_ffff,
                    0x8000_0000,
                    u32::MAX,
                    rng.next_u64() as u32,
                ][rng.below(6)];
                v[i..i + 4].copy_from_slice(&x.to_le_bytes());
            }
            _ => {}
        }
    }
    v
}

/// What the bytes are fed to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Target {
    /// `config::parse` (the TOML config).
    Config,
    /// A mesh file by extension: `mesh::load` (PLY, OBJ, STL).
    Mesh(&'static str),
    /// A colour PNG (`imaging::read_rgb`) and the same bytes as a depth PNG.
    Png,
    /// One of a BOP scene's JSON files, picked by the first byte, in a scene that is
    /// otherwise good; the scene is opened and every frame, pose and mask read.
    BopScene,
    /// `models_info.json`.
    ModelsInfo,
    /// A BOP19 results CSV.
    Results,
    /// The stored reference's manifest (or, by the first byte, one of its PNGs).
    Manifest,
    /// A V4L2 buffer: the first 8 bytes pick the format and its width, height and stride.
    V4l2,
}

impl Target {
    /// The cargo-fuzz target's name (`fuzz/fuzz_targets/<name>.rs`).
    pub fn fuzz_name(&self) -> String {
        match self {
            Target::Config => "config".into(),
            Target::Mesh(ext) => format!("mesh_{ext}"),
            Target::Png => "png".into(),
            Target::BopScene => "bop_scene".into(),
            Target::ModelsInfo => "models_info".into(),
            Target::Results => "results".into(),
            Target::Manifest => "manifest".into(),
            Target::V4l2 => "v4l2".into(),
        }
    }
}

/// A scratch folder for one target: the files the bytes are written to, and for the BOP scene
/// and the state directory a good one made once.
pub struct Scratch {
    dir: PathBuf,
}

impl Scratch {
    /// Under `root`, with the good scene and state a target needs.
    pub fn new(root: &Path, target: Target) -> Scratch {
        let dir = root.join(format!("{target:?}").replace(['(', ')', '"'], "_"));
        std::fs::create_dir_all(&dir).unwrap();
        match target {
            Target::BopScene => good_scene(&dir),
            Target::Manifest => good_state(&dir),
            // The part a fuzzed config may name.
            Target::Config => std::fs::write(
                dir.join("part.obj"),
                "v 0 0 0\nv 10 0 0\nv 0 10 0\nv 0 0 10\nf 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n",
            )
            .unwrap(),
            _ => {}
        }
        Scratch { dir }
    }

    /// Feeds `bytes` to `target`.
    pub fn feed(&self, target: Target, bytes: &[u8]) -> Result<(), String> {
        let dir = &self.dir;
        let write = |name: &str| {
            let p = dir.join(name);
            std::fs::write(&p, bytes).unwrap();
            p
        };
        match target {
            Target::Config => {
                let text = String::from_utf8_lossy(bytes);
                superpose::config::parse(&dir.join("fuzz.toml"), &text)
                    .map(drop)
                    .map_err(|e| e.to_string())
            }
            Target::Mesh(ext) => {
                let p = write(&format!("fuzz.{ext}"));
                superpose::mesh::load(&p, superpose::mesh::Units::Auto)
                    .map(drop)
                    .map_err(|e| e.to_string())
            }
            Target::Png => {
                let p = write("fuzz.png");
                let colour = superpose::imaging::read_rgb(&p).map(drop);
                let depth = superpose::imaging::DepthImage::read_png(&p, 0.001).map(drop);
                colour.and(depth).map_err(|e| e.to_string())
            }
            Target::BopScene => {
                let (name, rest) = split_choice(
                    bytes,
                    &["scene_camera.json", "scene_gt.json", "scene_gt_info.json"],
                );
                let scene_dir = dir.join("test/000001");
                let p = scene_dir.join(name);
                let good = std::fs::read(p.with_extension("good")).unwrap();
                std::fs::write(&p, rest).unwrap();
                let result = read_scene(&scene_dir);
                std::fs::write(&p, good).unwrap();
                result
            }
            Target::ModelsInfo => {
                let p = write("models_info.json");
                superpose::bop::read_models_info(&p)
                    .map(drop)
                    .map_err(|e| e.to_string())
            }
            Target::Results => {
                let p = write("results.csv");
                superpose::bop::read_results(&p)
                    .map(drop)
                    .map_err(|e| e.to_string())
            }
            Target::Manifest => {
                let state = dir.join("state");
                let manifest = std::fs::read_to_string(state.join("reference.json")).unwrap();
                let folder: serde_json::Value = serde_json::from_str(&manifest).unwrap();
                let folder = state.join(folder["dir"].as_str().unwrap());
                let (name, rest) =
                    split_choice(bytes, &["reference.json", "image.png", "mask.png"]);
                let p = if name == "reference.json" {
                    state.join(name)
                } else {
                    folder.join(name)
                };
                let good = std::fs::read(&p).unwrap();
                std::fs::write(&p, rest).unwrap();
                let result = superpose::state::ReferenceStore::new(&state)
                    .load()
                    .map(drop)
                    .map_err(|e| e.to_string());
                std::fs::write(&p, good).unwrap();
                result
            }
            Target::V4l2 => v4l2(bytes),
        }
    }
}

/// One cargo-fuzz input (`fuzz/`): fed to `target` in a scratch folder made once per process;
/// a refusal of more than one line is a finding, as a panic is. [`Target::V4l2`] and the
/// others as [`Scratch::feed`]; Modbus frames go to [`fuzz_modbus`].
pub fn fuzz_one(target: Target, data: &[u8]) {
    static SCRATCH: std::sync::OnceLock<Scratch> = std::sync::OnceLock::new();
    let scratch = SCRATCH.get_or_init(|| {
        let root = std::env::temp_dir().join(format!("superpose-fuzz-{}", std::process::id()));
        Scratch::new(&root, target)
    });
    if let Err(e) = scratch.feed(target, data) {
        assert!(
            !e.trim().contains('\n'),
            "a refusal of more than one line: {e}"
        );
    }
}

/// One cargo-fuzz input of raw Modbus TCP bytes, sent to a server started once per process;
/// every 64th input checks that the server still answers a good read.
pub fn fuzz_modbus(data: &[u8]) {
    use std::sync::atomic::{AtomicU64, Ordering};
    static SERVER: std::sync::OnceLock<std::net::SocketAddr> = std::sync::OnceLock::new();
    static COUNT: AtomicU64 = AtomicU64::new(0);
    let addr = *SERVER.get_or_init(|| {
        modbus::start(superpose::plc::server::ServerSettings {
            idle_timeout: std::time::Duration::from_millis(200),
            max_clients: 64,
            ..Default::default()
        })
        .0
    });
    modbus::raw(addr, data, std::time::Duration::from_millis(2));
    if COUNT.fetch_add(1, Ordering::Relaxed) % 64 == 63 {
        modbus::healthy(addr);
    }
}

/// The first byte picks one of `names`; the rest is the file.
fn split_choice<'a>(bytes: &'a [u8], names: &[&'static str]) -> (&'static str, &'a [u8]) {
    match bytes.split_first() {
        Some((&b, rest)) => (names[b as usize % names.len()], rest),
        None => (names[0], bytes),
    }
}

fn read_scene(dir: &Path) -> Result<(), String> {
    let scene = superpose::bop::Scene::open(dir).map_err(|e| e.to_string())?;
    for im in scene.image_ids() {
        scene.read_frame(im).map_err(|e| e.to_string())?;
        if let Some((gi, _)) = scene.gt_of(im, 1) {
            let _ = scene.visib_fract(im, gi);
            scene.read_mask_visib(im, gi).map_err(|e| e.to_string())?;
        }
    }
    Ok(())
}

fn v4l2(bytes: &[u8]) -> Result<(), String> {
    use superpose::camera::v4l2::{DepthEncoding, StreamFormat, decode_color, decode_depth};
    if bytes.len() < 8 {
        return Err("short".into());
    }
    let fourccs = [
        *b"YUYV", *b"MJPG", *b"RGB3", *b"Z16 ", *b"GREY", *b"GRBG", *b"BA81", *b"Y16 ", *b"Y10B",
    ];
    let u16_at = |i: usize| u16::from_le_bytes([bytes[i], bytes[i + 1]]) as u32;
    let fmt = StreamFormat {
        fourcc: fourccs[bytes[0] as usize % fourccs.len()],
        // Small sizes mostly (where the buffers fit), any size sometimes.
        width: if bytes[1] & 1 == 0 {
            u16_at(2) % 64
        } else {
            u16_at(2) * 4
        },
        height: if bytes[1] & 2 == 0 {
            u16_at(4) % 64
        } else {
            u16_at(4) * 4
        },
        stride: u16_at(6) % 512,
    };
    let buf = &bytes[8..];
    if matches!(&fmt.fourcc, b"Z16 " | b"Y16 " | b"Y10B") {
        let encoding = if bytes[1] & 4 == 0 {
            DepthEncoding::Depth { scale_m: 0.001 }
        } else {
            DepthEncoding::KINECT_10BIT
        };
        decode_depth(&fmt, buf, &encoding).map(drop)
    } else {
        decode_color(&fmt, buf).map(drop)
    }
}

/// A one-frame BOP scene with the part visible; `*.good` copies of its JSON files.
fn good_scene(dataset: &Path) {
    use superpose::bop::scene::GtInstance;
    use superpose::bop::{GtEntry, GtInfo, SceneWriter};
    let k = superpose::geometry::Intrinsics::new(100.0, 100.0, 16.0, 12.0, 32, 24);
    let color = image::RgbImage::from_pixel(32, 24, image::Rgb([120, 80, 40]));
    let mut depth = superpose::imaging::DepthImage::new(32, 24);
    depth.data.iter_mut().for_each(|z| *z = 0.5);
    let mut mask = superpose::imaging::Mask::new(32, 24);
    mask.data[12 * 32 + 16] = true;
    let pose = superpose::geometry::PoseCo::from_parts(
        nalgebra::UnitQuaternion::identity(),
        nalgebra::Vector3::new(0.0, 0.0, 0.5),
    );
    let mut w = SceneWriter::create(dataset, "test", 1, 1.0).unwrap();
    let inst = GtInstance {
        gt: GtEntry::from_pose(1, &pose),
        info: GtInfo {
            bbox_obj: [16, 12, 1, 1],
            bbox_visib: [16, 12, 1, 1],
            px_count_all: 1,
            px_count_valid: 1,
            px_count_visib: 1,
            visib_fract: 1.0,
        },
        mask: &mask,
        mask_visib: &mask,
    };
    let frame = superpose::frame::RgbdFrame {
        seq: 0,
        stamp: std::time::Duration::ZERO,
        color,
        depth,
        intrinsics: k,
        depth_edge_px: 0.0,
        depth_sigma_per_m2: 0.0,
    };
    w.write_frame(0, &frame, &[inst]).unwrap();
    let dir = w.finish().unwrap();
    for name in ["scene_camera.json", "scene_gt.json", "scene_gt_info.json"] {
        let p = dir.join(name);
        std::fs::copy(&p, p.with_extension("good")).unwrap();
    }
}

/// A state directory with a stored reference.
fn good_state(dir: &Path) {
    let k = superpose::geometry::Intrinsics::new(100.0, 100.0, 16.0, 12.0, 32, 24);
    let color = image::RgbImage::from_pixel(32, 24, image::Rgb([120, 80, 40]));
    let mut mask = superpose::imaging::Mask::new(32, 24);
    for i in 100..300 {
        mask.data[i] = true;
    }
    let pose = superpose::geometry::PoseCo::from_parts(
        nalgebra::UnitQuaternion::identity(),
        nalgebra::Vector3::new(0.0, 0.0, 0.5),
    );
    let r = superpose::state::Reference::from_frame(&color, &mask, pose, k);
    superpose::state::ReferenceStore::new(dir.join("state"))
        .save(&r)
        .unwrap();
}
