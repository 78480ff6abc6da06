//! Helpers shared by the integration tests.
#![allow(dead_code)]

use std::path::PathBuf;

/// The project's shared real data (`../shared/data` beside the repository). Set
/// `SUPERPOSE_SHARED_DATA` to point elsewhere. Tests that need it fail with this message
/// rather than pass without it.
pub fn shared_data() -> PathBuf {
    let candidates = [
        std::env::var_os("SUPERPOSE_SHARED_DATA").map(PathBuf::from),
        Some(PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/data")),
        Some(PathBuf::from("/work/shared/data")),
    ];
    candidates
        .into_iter()
        .flatten()
        .find(|p| p.join("gear_industreal_isaacgymenvs").is_dir())
        .expect("shared data not found: set SUPERPOSE_SHARED_DATA to the folder holding gear_industreal_isaacgymenvs/")
}

pub fn gear_obj() -> PathBuf {
    shared_data().join("gear_industreal_isaacgymenvs/industreal_gear_small.obj")
}

pub fn can_ply() -> PathBuf {
    shared_data().join("lmo_can_example_sam6d/obj_000005.ply")
}

/// The real LM-O frame of ../shared/data laid out as a one-frame BOP scene (image 0) under
/// `root`, so it is read by the same scene reader as every dataset. Returns the scene folder.
pub fn lmo_scene(root: &std::path::Path) -> PathBuf {
    let dir = shared_data().join("lmo_can_example_sam6d");
    let scene_dir = superpose::bop::Scene::path(root, "test", 2);
    for sub in ["rgb", "depth"] {
        std::fs::create_dir_all(scene_dir.join(sub)).unwrap();
        std::fs::copy(
            dir.join(format!("{sub}.png")),
            scene_dir.join(sub).join("000000.png"),
        )
        .unwrap();
    }
    let cam: superpose::bop::CameraEntry =
        serde_json::from_slice(&std::fs::read(dir.join("camera.json")).unwrap()).unwrap();
    let cams = std::collections::BTreeMap::from([(0u32, cam)]);
    std::fs::write(
        scene_dir.join("scene_camera.json"),
        serde_json::to_vec(&cams).unwrap(),
    )
    .unwrap();
    scene_dir
}

/// Runs `cmd` and returns its output; panics with its stderr unless it exited with 0.
pub fn run_ok(cmd: &mut std::process::Command) -> std::process::Output {
    let out = cmd
        .output()
        .unwrap_or_else(|e| panic!("{:?}: {e}", cmd.get_program()));
    assert!(
        out.status.success(),
        "{:?} failed ({}): {}",
        cmd.get_program(),
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// The classical (weight-free) pipeline over `part`, its symmetry found from the mesh,
/// default thresholds.
pub fn classical_pipeline(part: &superpose::mesh::Mesh) -> superpose::pipeline::Pipeline {
    let model = superpose::pose::PoseModel::new(
        std::sync::Arc::new(part.clone()),
        &superpose::mesh::symmetry::SymmetrySpec::Auto,
    );
    let (estimator, segmenter, matcher) = superpose::assemble::stages(None).unwrap();
    superpose::pipeline::Pipeline::new(model, estimator, segmenter, matcher, Default::default())
}

/// The Python of the venv `scripts/setup.sh` makes (pymodbus, selenium, prometheus-client).
pub fn python() -> PathBuf {
    std::env::var_os("SUPERPOSE_PYTHON")
        .map(Into::into)
        .unwrap_or_else(|| {
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(".venv/bin/python")
        })
}

/// A 20-tooth gear (module 1 mm) standing still in a 10-frame hw_sim scene under `root`: the
/// dataset, the mesh, and the operator's click (the most interior pixel of its first visible
/// mask).
pub fn still_gear(root: &std::path::Path, seed: u64) -> (PathBuf, PathBuf, (u32, u32)) {
    use hw_sim::gear::{GearParams, spur_gear};
    use hw_sim::{CameraPreset, Scenario, Simulation};
    let p = GearParams::new(20, 0.001, 0.008, 0.005);
    let gear = spur_gear(&p).unwrap();
    let mesh = root.join("gear.obj");
    hw_sim::gear::write_obj(&gear, &p, &mesh, [0.75, 0.55, 0.2]).unwrap();
    let mut sim = Simulation::new(
        gear,
        Scenario::Static,
        10,
        seed,
        CameraPreset::D435,
        Some(p),
    );
    let ds = root.join("ds");
    let (dir, _) = hw_sim::writer::write_dataset(&mut sim, &ds, seed, &p.symmetries()).unwrap();
    let s = superpose::bop::Scene::open(&dir).unwrap();
    let im = s.image_ids()[0];
    let (gi, _) = s.gt_of(im, 1).unwrap();
    let click = s
        .read_mask_visib(im, gi)
        .unwrap()
        .most_interior_point()
        .unwrap();
    (ds, mesh, click)
}

/// The daemon's config over [`still_gear`]'s files: the scene replayed at the pipeline's
/// pace and looped, the click (without one the daemon waits for a command), Modbus on a free
/// port taking commands from 127.0.0.1, the state folder under `root`, and `sections` (whole
/// TOML sections) added.
pub fn still_gear_config(
    root: &std::path::Path,
    ds: &std::path::Path,
    mesh: &std::path::Path,
    click: Option<(u32, u32)>,
    sections: &str,
) -> superpose::config::Config {
    let enroll = click.map_or(String::new(), |(x, y)| {
        format!("[enroll]\npoint = [{x}, {y}]\n")
    });
    let cfg = root.join("superpose.toml");
    std::fs::write(
        &cfg,
        format!(
            r#"
[camera]
source = "sim"
dataset = "{ds}"
scene = 1
realtime = false
loop = true

[object]
mesh = "{mesh}"
units = "mm"
symmetry = "auto"

{enroll}
[modbus]
listen = "127.0.0.1:0"
write_allow = ["127.0.0.1"]

[state]
dir = "{state}"

{sections}
"#,
            ds = ds.display(),
            mesh = mesh.display(),
            state = root.join("state").display()
        ),
    )
    .unwrap();
    superpose::config::load(&cfg).unwrap()
}

/// Waits until `f` holds, failing the test after `hang` (a hung daemon, not a slow machine).
pub fn wait_until(what: &str, hang: std::time::Duration, f: impl Fn() -> bool) {
    let t0 = std::time::Instant::now();
    while !f() {
        assert!(t0.elapsed() < hang, "hung waiting for {what}");
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
}

/// The result block's registers 0–38 and 100–115 over Modbus, decoded.
pub async fn read_registers(
    ctx: &mut tokio_modbus::client::Context,
) -> superpose::plc::registers::Decoded {
    use tokio_modbus::prelude::Reader;
    let r = ctx.read_holding_registers(0, 39).await.unwrap().unwrap();
    let m = ctx.read_input_registers(100, 16).await.unwrap().unwrap();
    superpose::plc::registers::Decoded::from_registers(
        &r,
        &m,
        superpose::plc::registers::WordOrder::Big,
    )
    .unwrap()
}

/// A daemon running in this process.
pub struct Daemon {
    /// Its Modbus address.
    pub modbus: std::net::SocketAddr,
    /// Its web address, with `[web] listen`.
    pub web: Option<std::net::SocketAddr>,
    /// Its OPC UA address, with `[opcua]`.
    pub opcua: Option<std::net::SocketAddr>,
    /// Cancelling stops it.
    pub stop: tokio_util::sync::CancellationToken,
    /// Its thread (`run`'s result).
    pub thread: std::thread::JoinHandle<Result<(), superpose::daemon::DaemonError>>,
}

/// Runs the daemon on `config` in this process and waits (up to `hang`) until it listens.
pub fn start_daemon(config: superpose::config::Config, hang: std::time::Duration) -> Daemon {
    let stop = tokio_util::sync::CancellationToken::new();
    let (modbus_tx, modbus_rx) = std::sync::mpsc::channel();
    let (web_tx, web_rx) = std::sync::mpsc::channel();
    let (opcua_tx, opcua_rx) = std::sync::mpsc::channel();
    let with_web = config.web.listen.is_some();
    let with_opcua = config.opcua.is_some();
    let opts = superpose::daemon::RunOptions {
        stop: Some(stop.clone()),
        bound: Some(modbus_tx),
        web_bound: Some(web_tx),
        opcua_bound: Some(opcua_tx),
        ..Default::default()
    };
    let thread = std::thread::spawn(move || superpose::daemon::run(&config, opts));
    let modbus = modbus_rx.recv_timeout(hang).unwrap();
    let web = with_web.then(|| web_rx.recv_timeout(hang).unwrap());
    let opcua = with_opcua.then(|| opcua_rx.recv_timeout(hang).unwrap());
    Daemon {
        modbus,
        web,
        opcua,
        stop,
        thread,
    }
}
