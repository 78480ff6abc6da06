//! `hw-sim`: the hardware simulator's command line (see DESIGN.md section 3).

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand};
use hw_sim::gear::{self, GearParams};
use hw_sim::scenario::Scenario;
use hw_sim::scene::{CameraPreset, Simulation};
use nalgebra::{Matrix4, Rotation3, Translation3, Vector3};
use superpose::bop::scene::ContinuousSymmetry;
use superpose::mesh::{self, Units};

#[derive(Parser)]
#[command(
    name = "hw-sim",
    version,
    about = "Hardware simulator for superpose: gears, RGB-D scenes, BOP output"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Writes an involute spur gear as OBJ (millimetres) with its MTL.
    Gear {
        /// Number of teeth.
        #[arg(long)]
        teeth: u32,
        /// Module, mm (outer diameter = (teeth + 2) × module).
        #[arg(long)]
        module: f64,
        /// Face width, mm.
        #[arg(long)]
        width: f64,
        /// Bore diameter, mm.
        #[arg(long, default_value_t = 0.0)]
        bore: f64,
        /// Hub diameter, mm (with --hub-height).
        #[arg(long, requires = "hub_height")]
        hub_diameter: Option<f64>,
        /// Hub height above the face, mm.
        #[arg(long, requires = "hub_diameter")]
        hub_height: Option<f64>,
        /// Keyway in the bore, `WIDTHxDEPTH` mm (breaks the rotational symmetry).
        #[arg(long)]
        keyway: Option<String>,
        /// Chamfer of the outline's edges, mm.
        #[arg(long, default_value_t = 0.0)]
        chamfer: f64,
        /// Tessellation, 1–8: detail 3 on a 40-tooth gear gives ~45 000 triangles.
        #[arg(long, default_value_t = 1)]
        detail: u32,
        /// The gear's centre in the file's coordinates, `X,Y,Z` mm (an origin off the part).
        #[arg(long)]
        origin: Option<String>,
        /// Output OBJ file.
        #[arg(long)]
        out: PathBuf,
    },
    /// Renders a scenario as a BOP scene with ground truth.
    Render {
        /// Part mesh (OBJ, PLY, STL).
        #[arg(long)]
        mesh: PathBuf,
        /// Units of the mesh file: mm, m or auto.
        #[arg(long, default_value = "auto")]
        units: Units,
        /// static, slow, fast, occlusion, out_of_view, long_absence, clutter, noise or bin.
        #[arg(long)]
        scenario: Scenario,
        /// Number of frames (30 fps).
        #[arg(long, default_value_t = 90)]
        frames: u32,
        /// Seed: the same seed gives the same bytes.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Camera preset: d435, kinect-nfov or d415-1080p (1920×1080).
        #[arg(long, default_value = "d435")]
        camera: CameraPreset,
        /// Declare an N-fold symmetry about the model's z axis through its bounding-box centre
        /// (for meshes not written by `hw-sim gear`, which records its own).
        #[arg(long)]
        symmetry_teeth: Option<u32>,
        /// Declare a continuous symmetry about the model's z axis through its bounding-box
        /// centre (a round peg, a plain cylinder).
        #[arg(long, conflicts_with = "symmetry_teeth")]
        symmetry_continuous: bool,
        /// With `--symmetry-teeth` or `--symmetry-continuous`: both faces (ends) are alike, so a
        /// half-turn about the model's x axis through the centre is a symmetry too (a plain
        /// box, a peg with the same ends).
        #[arg(long)]
        symmetry_flip: bool,
        /// Write each frame as a real camera's V4L2 streams deliver it and superpose registers
        /// it (realsense: YUYV + Z16, depth sensor 14.7 mm beside; kinect: Bayer + Y10B
        /// disparity, both lenses distorting) instead of the aligned render.
        #[arg(long)]
        streams: Option<String>,
        /// Output dataset folder.
        #[arg(long)]
        out: PathBuf,
    },
    /// A simulated PLC: polls the register map, checks it, runs a command round trip.
    Plc {
        /// The appliance, HOST:PORT.
        #[arg(long)]
        addr: std::net::SocketAddr,
        /// Polls per second.
        #[arg(long, default_value_t = 10.0)]
        hz: f64,
        /// How long to poll, seconds.
        #[arg(long, default_value_t = 10.0)]
        seconds: f64,
        /// 32-bit word order of the appliance: big or little.
        #[arg(long, default_value = "big")]
        word_order: String,
        /// At the end, command 2 (enroll at X,Y).
        #[arg(long, value_name = "X,Y")]
        enroll: Option<String>,
        /// At the end, command 1 (re-register now).
        #[arg(long)]
        reregister: bool,
        /// After polling, N pick cycles in trigger mode: trigger (9) with an id, wait for
        /// done, read every part (pose, robot block, pick), next (10) past the last.
        #[arg(long, value_name = "N")]
        pick_cycles: Option<usize>,
    },
}

fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "info".into()),
        )
        .with_writer(std::io::stderr)
        .init();
    match run(Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("hw-sim: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Gear {
            teeth,
            module,
            width,
            bore,
            hub_diameter,
            hub_height,
            keyway,
            chamfer,
            detail,
            origin,
            out,
        } => {
            let numbers =
                |text: &str, sep: char, n: usize, what: &str| -> anyhow::Result<Vec<f64>> {
                    let v: Vec<f64> = text
                        .split(sep)
                        .map(|c| c.trim().parse::<f64>())
                        .collect::<Result<_, _>>()
                        .map_err(|_| anyhow::anyhow!("{what} {text:?}: not numbers"))?;
                    anyhow::ensure!(v.len() == n, "{what} {text:?}: {n} numbers expected");
                    Ok(v.into_iter().map(|x| x * 1e-3).collect())
                };
            let keyway = keyway
                .map(|k| numbers(&k, 'x', 2, "--keyway").map(|v| (v[0], v[1])))
                .transpose()?;
            let origin_offset_m = match origin {
                Some(o) => {
                    let v = numbers(&o, ',', 3, "--origin")?;
                    [v[0], v[1], v[2]]
                }
                None => [0.0; 3],
            };
            let p = GearParams {
                hub: hub_diameter
                    .zip(hub_height)
                    .map(|(d, h)| (d * 1e-3, h * 1e-3)),
                keyway,
                chamfer_m: chamfer * 1e-3,
                detail,
                origin_offset_m,
                ..GearParams::new(teeth, module * 1e-3, width * 1e-3, bore * 1e-3)
            };
            let mesh = gear::spur_gear(&p)
                .map_err(anyhow::Error::msg)
                .context("gear")?;
            gear::write_obj(&mesh, &p, &out, [0.62, 0.64, 0.68])
                .with_context(|| format!("writing {}", out.display()))?;
            println!(
                "{}: {} teeth, module {module} mm, outer diameter {:.2} mm, {} triangles, {} symmetries besides the identity",
                out.display(),
                teeth,
                p.outer_diameter_m() * 1e3,
                mesh.triangles.len(),
                p.symmetries().len()
            );
        }
        Command::Render {
            mesh: path,
            units,
            scenario,
            frames,
            seed,
            camera,
            symmetry_teeth,
            symmetry_continuous,
            symmetry_flip,
            streams,
            out,
        } => {
            if symmetry_flip && symmetry_teeth.is_none() && !symmetry_continuous {
                bail!("--symmetry-flip adds to --symmetry-teeth N or --symmetry-continuous");
            }
            if frames == 0 {
                bail!("--frames must be at least 1");
            }
            let part = mesh::load(&path, units)?;
            let family = gear::read_params(&path);
            let mut symmetries: Vec<Matrix4<f64>> = match (family, symmetry_teeth) {
                (_, Some(n)) => about_center_z(&part, n),
                (Some(p), None) => p.symmetries(),
                (None, None) => Vec::new(),
            };
            if symmetry_flip {
                // Each turn followed by the half-turn (BOP lists the group's elements; with a
                // continuous symmetry, the half-turn alone: the reader composes them).
                let flip = about_center(&part, &Vector3::x_axis(), std::f64::consts::PI);
                let turns: Vec<Matrix4<f64>> = std::iter::once(Matrix4::identity())
                    .chain(symmetries.iter().copied())
                    .collect();
                symmetries.extend(turns.iter().map(|t| t * flip));
            }
            let continuous = symmetry_continuous.then(|| ContinuousSymmetry {
                axis: [0.0, 0.0, 1.0],
                offset: (part.bbox_center().coords * 1000.0).into(),
            });
            let mut sim = Simulation::new(part, scenario, frames, seed, camera, family);
            let rig = match streams.as_deref() {
                None => None,
                Some("realsense") => Some(hw_sim::streams::Rig::realsense(sim.intrinsics)),
                Some("kinect") => Some(hw_sim::streams::Rig::kinect(sim.intrinsics)),
                Some(other) => bail!("--streams {other:?}: realsense or kinect"),
            };
            let (dir, summary) = hw_sim::writer::write_dataset_through(
                &mut sim,
                &out,
                seed,
                &symmetries,
                continuous,
                rig.as_ref(),
            )?;
            println!(
                "{}: {} frames of {} ({} with the part visible), peak {:.2} m/s and {:.0} deg/s, max occlusion {:.0} %",
                dir.display(),
                summary.frames,
                summary.scenario,
                summary.frames_visible,
                summary.peak_speed_m_s,
                summary.peak_angular_speed_deg_s,
                summary.max_occlusion * 100.0
            );
        }
        Command::Plc {
            addr,
            hz,
            seconds,
            word_order,
            enroll,
            reregister,
            pick_cycles,
        } => {
            let word_order = match word_order.as_str() {
                "big" => superpose::plc::registers::WordOrder::Big,
                "little" => superpose::plc::registers::WordOrder::Little,
                o => bail!("--word-order {o:?}: expected big or little"),
            };
            let command = match (enroll, reregister) {
                (Some(p), _) => {
                    let (x, y) = p.split_once(',').context("--enroll X,Y")?;
                    Some((
                        2,
                        x.trim().parse().context("--enroll X")?,
                        y.trim().parse().context("--enroll Y")?,
                    ))
                }
                (None, true) => Some((1, 0, 0)),
                (None, false) => None,
            };
            let opts = hw_sim::plc::PlcOptions {
                addr,
                hz,
                seconds,
                word_order,
                command,
            };
            let rt = tokio::runtime::Builder::new_current_thread()
                .enable_all()
                .build()?;
            let report = rt.block_on(hw_sim::plc::run(&opts, &mut std::io::stdout()))?;
            if !report.ok(command.is_some()) {
                bail!("the register map failed its checks (see above)");
            }
            if let Some(n) = pick_cycles {
                let pick =
                    rt.block_on(hw_sim::plc::pick_cycles(&opts, n, &mut std::io::stdout()))?;
                if pick.errors > 0 || pick.cycles < n {
                    bail!("the pick cycles failed their checks (see above)");
                }
            }
        }
    }
    Ok(())
}

/// Rotations by 360°/n about the model z axis through the bounding-box centre (identity excluded).
fn about_center_z(mesh: &mesh::Mesh, n: u32) -> Vec<Matrix4<f64>> {
    (1..n.max(1))
        .map(|k| {
            about_center(
                mesh,
                &Vector3::z_axis(),
                std::f64::consts::TAU * k as f64 / n as f64,
            )
        })
        .collect()
}

/// The rotation by `angle` about `axis` through `mesh`'s bounding-box centre.
fn about_center(
    mesh: &mesh::Mesh,
    axis: &nalgebra::Unit<Vector3<f64>>,
    angle: f64,
) -> Matrix4<f64> {
    let c = mesh.bbox_center().coords;
    let r = Rotation3::from_axis_angle(axis, angle);
    Translation3::from(c - r * c).to_homogeneous() * r.to_homogeneous()
}
