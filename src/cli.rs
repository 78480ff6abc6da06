//! Command-line interface (DESIGN.md section 3). Subcommands land here as the pipeline grows;
//! each one is a thin call into the library.

use std::path::PathBuf;

use clap::{Parser, Subcommand};
use superpose::mesh::{self, Units};
use superpose::{bop, eval};

/// Why a command failed: bad input (exit 2) or a runtime failure (exit 1).
pub enum Failure {
    /// Usage, configuration or input file error.
    Input(anyhow::Error),
    /// Something failed while running.
    Runtime(anyhow::Error),
}

#[derive(Parser)]
#[command(
    name = "superpose",
    version,
    about = "6D pose of a part from its CAD model and an RGB-D camera"
)]
pub struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Loads a CAD file and prints what the appliance will use: units decision, size,
    /// diameter, triangles, colours. Check this before pointing the config at a new part.
    MeshInfo {
        /// OBJ, PLY or STL file.
        file: PathBuf,
        /// mm, m or auto.
        #[arg(long, default_value = "auto")]
        units: Units,
    },
    /// Runs the pipeline over a BOP sequence as if live; writes BOP19 results and a report.
    Eval {
        /// Dataset folder (with models/ and test/).
        #[arg(long)]
        dataset: PathBuf,
        /// Scene id.
        #[arg(long, default_value_t = 1)]
        scene: u32,
        /// Object id.
        #[arg(long, default_value_t = 1)]
        obj_id: u32,
        /// click, reference or gt-mask.
        #[arg(long, default_value = "click")]
        init: eval::InitMode,
        /// Config: the part (mesh, units, symmetry) and the pipeline thresholds.
        #[arg(long)]
        config: Option<PathBuf>,
        /// State directory: a click run stores its reference there, a reference run reads it.
        #[arg(long)]
        state: Option<PathBuf>,
        /// Recorded frame rate of the sequence.
        #[arg(long, default_value_t = 30.0)]
        fps: f64,
        /// Split folder.
        #[arg(long, default_value = "test")]
        split: String,
        /// BOP19 results CSV to write.
        #[arg(long)]
        results: Option<PathBuf>,
        /// JSON report to write.
        #[arg(long)]
        report: Option<PathBuf>,
        /// Play the frames at `--fps` against the pipeline's cost: `measured` (its wall time)
        /// or `TRACK_MS,SEARCH_MS` (declared, reproducible); frames that arrive while it is
        /// busy are dropped and every PLC read is scored (the report's `realtime` block).
        #[arg(long)]
        realtime: Option<eval::realtime::CostModel>,
        /// Score the matcher alone: the reference in `--state` against every frame, a hit when
        /// its first prompt is inside the visible mask (no pipeline, no results CSV).
        #[arg(long)]
        match_only: bool,
        /// Publish every pose the pipeline finds, with its evidence (no verification): for
        /// measuring what the verification would refuse, on a corpus.
        #[arg(long)]
        no_verify: bool,
        /// The registration's acceptance threshold instead of the config's (or the default
        /// 0.6): on a corpus, every candidate that passes the other checks above it is
        /// published, which measures where the threshold must lie.
        #[arg(long, value_name = "C")]
        accept_confidence: Option<f64>,
        /// Every frame a trigger for up to N instances of the part (a bin): each found pose
        /// scored against every ground-truth instance of the object (no tracking, no results
        /// CSV; the report is `eval::instances`'s).
        #[arg(long, value_name = "N")]
        instances: Option<usize>,
        /// Writes every frame with the poses drawn into DIR (PNG per image id: the estimate
        /// green, the ground truth magenta, the click a white cross).
        #[arg(long, value_name = "DIR")]
        overlay: Option<PathBuf>,
        /// Writes a plot (SVG) of ADD-S, confidence and events over the frames.
        #[arg(long, value_name = "FILE")]
        plot: Option<PathBuf>,
    },
    /// The daemon: camera → pipeline → Modbus TCP, until SIGTERM or SIGINT.
    Run {
        /// The TOML config.
        #[arg(long)]
        config: PathBuf,
        /// Modbus address, overriding `[modbus] listen` (e.g. 127.0.0.1:5020).
        #[arg(long)]
        listen: Option<std::net::SocketAddr>,
        /// The operator's web page and /metrics at this address, overriding `[web] listen`
        /// (e.g. 127.0.0.1:8080).
        #[arg(long)]
        web: Option<std::net::SocketAddr>,
    },
    /// The click: segments the part at a pixel of a frame, registers it and stores the reference.
    Enroll {
        /// The TOML config.
        #[arg(long)]
        config: PathBuf,
        /// Pixel "X,Y" on the part (default: `[enroll] point`).
        #[arg(long, value_parser = parse_point)]
        point: Option<(f64, f64)>,
        /// Which frame of the camera (default: the first).
        #[arg(long)]
        frame: Option<u64>,
        /// Which recipe (`[[part]] name`; default: the first part).
        #[arg(long)]
        part: Option<String>,
    },
    /// Records what the config's camera sees as a BOP scene (rgb, depth, scene_camera.json) in
    /// OUT/test/000001, to replay (`source = "bop"`) and evaluate a site's sequence.
    Record {
        /// The TOML config (its `[camera]`).
        #[arg(long)]
        config: PathBuf,
        /// Frames to record.
        #[arg(long)]
        frames: u32,
        /// The dataset folder to write.
        #[arg(long)]
        out: PathBuf,
        /// Stop before the images pass this size, MB.
        #[arg(long, default_value_t = 2000.0)]
        max_mb: f64,
    },
    /// Checks a configuration file: exit 0, or one line naming the file, line and key (exit 2).
    CheckConfig {
        /// The TOML file.
        file: PathBuf,
    },
    /// Pools the published poses of eval reports: the confidence's reliability table, AUROC
    /// and the lowest threshold with at most 1 wrong pose in 10 000 (JSON to --out or stdout).
    Calibrate {
        /// Eval reports (`superpose eval --report`).
        #[arg(required = true)]
        reports: Vec<PathBuf>,
        /// The threshold to report what it keeps (the pipeline's acceptance score).
        #[arg(long, default_value_t = 0.3)]
        threshold: f64,
        /// JSON file to write.
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Hand-eye calibration from a stations CSV (the robot's flange pose and the part's pose
    /// the appliance published, at 6–20 stations): prints the camera's pose and the residuals,
    /// for eye-to-hand as the `[robot]` lines of the config.
    Handeye {
        /// The stations (see `robot::handeye::read_stations` or README "The robot frame").
        stations: PathBuf,
        /// eye-to-hand (camera fixed, the robot holds the part) or eye-in-hand.
        #[arg(long, default_value = "eye-to-hand")]
        mount: String,
        /// The robot's rotation convention: quaternion, kuka_abc, fanuc_wpr, ur_rotvec, zyx_deg.
        #[arg(long)]
        convention: String,
    },
    /// Lists the V4L2 nodes (formats, sizes, rates) and the pairs that look like an RGB-D
    /// camera, with the `[camera]` lines to use.
    Cameras {
        /// Where the nodes are.
        #[arg(long, default_value = "/dev")]
        dev: PathBuf,
    },
    /// Summarises a BOP scene folder (frames, ground truth, visibility).
    SceneInfo {
        /// A scene folder such as DATASET/test/000001.
        dir: PathBuf,
    },
}

fn parse_point(s: &str) -> Result<(f64, f64), String> {
    let (x, y) = s
        .split_once(',')
        .ok_or_else(|| format!("{s:?}: expected X,Y in pixels"))?;
    let num = |v: &str| {
        v.trim()
            .parse::<f64>()
            .ok()
            .filter(|v| v.is_finite() && *v >= 0.0)
            .ok_or_else(|| format!("{s:?}: {v:?} is not a pixel coordinate"))
    };
    Ok((num(x)?, num(y)?))
}

fn daemon_failure(e: superpose::daemon::DaemonError) -> Failure {
    match e.exit_code() {
        2 => Failure::Input(e.into()),
        _ => Failure::Runtime(e.into()),
    }
}

fn eval_failure(e: eval::EvalError) -> Failure {
    match e {
        eval::EvalError::Output(_) => Failure::Runtime(e.into()),
        e => Failure::Input(e.into()),
    }
}

/// `superpose calibrate`: the pooled calibration, as JSON, and a table on stderr.
fn calibrate(
    reports: &[PathBuf],
    threshold: f64,
    out: Option<&std::path::Path>,
) -> Result<(), Failure> {
    let mut poses = Vec::new();
    for r in reports {
        poses.extend(eval::calibration::read_report(r).map_err(eval_failure)?);
    }
    let c = eval::calibration::calibrate(&poses, threshold);
    eprintln!("confidence   poses  right  wrong");
    for b in &c.bins {
        eprintln!(
            "{:.1}–{:.1}  {:>8}  {:>5}  {:>5}",
            b.from,
            b.to,
            b.poses,
            b.right_fraction
                .map_or("-".to_string(), |f| format!("{:.3}", f)),
            b.wrong
        );
    }
    let kept = |a: &eval::calibration::AtThreshold| {
        a.right_kept_fraction
            .map_or("-".into(), |f| format!("{:.2} %", f * 100.0))
    };
    eprintln!(
        "{} poses ({} right, {} off, {} wrong), AUROC {}; at {:.3}: {} wrong kept, {} of the right kept; safe threshold {:.3}: {} of the right kept",
        c.poses,
        c.right,
        c.off,
        c.wrong,
        c.auroc.map_or("-".into(), |a| format!("{a:.4}")),
        c.at_default.threshold,
        c.at_default.wrong_kept,
        kept(&c.at_default),
        c.safe_threshold.threshold,
        kept(&c.safe_threshold),
    );
    write_report(out, &c)
}

/// A JSON report to `path` (atomically), or to stdout.
fn write_report(
    path: Option<&std::path::Path>,
    report: &impl serde::Serialize,
) -> Result<(), Failure> {
    let json = serde_json::to_string_pretty(report).expect("report serialises");
    match path {
        Some(p) => superpose::atomic::write_atomic(p, format!("{json}\n").as_bytes())
            .map_err(|e| Failure::Runtime(anyhow::anyhow!("{}: {e}", p.display()))),
        None => {
            println!("{json}");
            Ok(())
        }
    }
}

pub fn run(cli: Cli) -> Result<(), Failure> {
    match cli.command {
        Command::Run {
            config,
            listen,
            web,
        } => {
            let c = superpose::config::load(&config).map_err(|e| Failure::Input(e.into()))?;
            let opts = superpose::daemon::RunOptions {
                listen,
                web,
                ..Default::default()
            };
            superpose::daemon::run(&c, opts).map_err(daemon_failure)?;
        }
        Command::Enroll {
            config,
            point,
            frame,
            part,
        } => {
            let c = superpose::config::load(&config).map_err(|e| Failure::Input(e.into()))?;
            let chosen = match &part {
                None => c.part(),
                Some(name) => c.parts.iter().find(|p| &p.name == name).ok_or_else(|| {
                    let names: Vec<&str> = c.parts.iter().map(|p| p.name.as_str()).collect();
                    Failure::Input(anyhow::anyhow!(
                        "{}: --part {name:?}: no such [[part]] (the config has {names:?})",
                        config.display()
                    ))
                })?,
            };
            let score =
                superpose::daemon::enroll(&c, chosen, point, frame).map_err(daemon_failure)?;
            println!(
                "enrolled: reference stored in {} (pose confidence {score:.2})",
                chosen.state_dir.display()
            );
        }
        Command::Record {
            config,
            frames,
            out,
            max_mb,
        } => {
            let c = superpose::config::load(&config).map_err(|e| Failure::Input(e.into()))?;
            let clock: std::sync::Arc<dyn superpose::camera::Clock> =
                std::sync::Arc::new(superpose::camera::SystemClock::new());
            let mut open =
                superpose::assemble::source(&c, clock).map_err(|e| Failure::Input(e.into()))?;
            let mut source = open().map_err(|e| {
                Failure::Runtime(anyhow::anyhow!("{}: camera: {e}", config.display()))
            })?;
            let max = (max_mb.max(0.0) * 1e6) as u64;
            let r = superpose::camera::record::record(source.as_mut(), frames, &out, max)
                .map_err(|e| Failure::Runtime(e.into()))?;
            println!(
                "recorded {} frames ({:.1} MB, {} corrupt skipped) in {}",
                r.frames,
                r.bytes as f64 / 1e6,
                r.bad,
                r.dir.display()
            );
            if let Some(why) = r.stopped {
                println!("{why}");
            }
        }
        Command::MeshInfo { file, units } => {
            let m = mesh::load(&file, units).map_err(|e| Failure::Input(e.into()))?;
            let (lo, hi) = m.bbox();
            let mm = |v: f64| v * 1000.0;
            println!("mesh        {}", file.display());
            println!("vertices    {}", m.positions.len());
            println!("triangles   {}", m.triangles.len());
            println!(
                "bbox        x {:.2}..{:.2}  y {:.2}..{:.2}  z {:.2}..{:.2} mm",
                mm(lo.x),
                mm(hi.x),
                mm(lo.y),
                mm(hi.y),
                mm(lo.z),
                mm(hi.z)
            );
            let c = m.bbox_center();
            println!(
                "centre      {:.2} {:.2} {:.2} mm (the pose refers to the file's origin, not this)",
                mm(c.x),
                mm(c.y),
                mm(c.z)
            );
            println!("diameter    {:.3} mm", mm(m.diameter()));
            println!("area        {:.1} mm²", m.surface_area() * 1e6);
            println!(
                "symmetry    {} (what `symmetry = \"auto\"` would use)",
                superpose::mesh::symmetry::detect(&m).description
            );
            let model = superpose::pose::PoseModel::new(
                std::sync::Arc::new(m.clone()),
                &superpose::mesh::symmetry::SymmetrySpec::None,
            );
            println!(
                "silhouette  at least {:.0} % of the diameter's disc (42 views; the search's least blob)",
                100.0 * model.least_area_fraction
            );
            println!(
                "appearance  normals: {}, vertex colours: {}, texture: {}",
                m.normals.is_some(),
                m.colors.is_some(),
                m.materials.iter().any(|x| x.texture.is_some())
            );
        }
        Command::Eval {
            dataset,
            scene,
            obj_id,
            init,
            config,
            state,
            fps,
            split,
            results,
            report,
            match_only,
            no_verify,
            accept_confidence,
            realtime,
            instances,
            overlay,
            plot,
        } => {
            let config = match &config {
                Some(p) => Some(superpose::config::load(p).map_err(|e| Failure::Input(e.into()))?),
                None => None,
            };
            let opts = eval::EvalOptions {
                dataset,
                split,
                scene_id: scene,
                obj_id,
                init,
                mesh: config.as_ref().map(|c| {
                    (
                        c.part().object.mesh.clone(),
                        c.part().object.units,
                        c.part().object.symmetry.clone(),
                    )
                }),
                settings: {
                    let mut s = config
                        .as_ref()
                        .map(|c| c.pipeline.supervisor.clone())
                        .unwrap_or_default();
                    if no_verify {
                        s.verify_register = superpose::pose::verify::Thresholds::NONE;
                        s.verify_track = superpose::pose::verify::Thresholds::NONE;
                    }
                    if let Some(c) = accept_confidence {
                        if !(0.0..=1.0).contains(&c) {
                            return Err(Failure::Input(anyhow::anyhow!(
                                "--accept-confidence {c}: must lie in 0..1"
                            )));
                        }
                        s.verify_register.min_confidence = c;
                    }
                    s
                },
                state,
                fps,
                config,
                realtime,
                overlay,
                progress: std::io::IsTerminal::is_terminal(&std::io::stderr()),
            };
            if let Some(max) = instances {
                let rep = eval::instances::run(&opts, max).map_err(eval_failure)?;
                write_report(report.as_deref(), &rep)?;
                eprintln!(
                    "{} triggers: {} of {} present parts found, {} poses published, {} wrong; rank τ median {}; trigger p50 {:.0} ms",
                    rep.triggers,
                    rep.present_found,
                    rep.present,
                    rep.found,
                    rep.wrong_pose_frames,
                    rep.rank_tau_median
                        .map_or("-".into(), |t| format!("{t:.2}")),
                    rep.time_ms.p50.unwrap_or(0.0)
                );
                return Ok(());
            }
            if match_only {
                let rep = eval::matching::run(&opts).map_err(eval_failure)?;
                write_report(report.as_deref(), &rep)?;
                let pct = |s: &eval::matching::MatchScore| {
                    format!(
                        "prompt inside {:.1} % of {} visible frames, not found on {:.1} % of {} absent",
                        s.prompt_inside_rate * 100.0,
                        rep.frames_visible,
                        s.not_found_absent_rate * 100.0,
                        rep.frames_absent
                    )
                };
                eprintln!(
                    "eval --match-only: {}: appearance {}; with blobs {}; p50 {:.1} ms",
                    rep.matcher,
                    pct(&rep.appearance),
                    pct(&rep.with_blobs),
                    rep.latency_ms.p50.unwrap_or(f64::NAN)
                );
                return Ok(());
            }
            let (rep, rows) = eval::run(&opts).map_err(eval_failure)?;
            if let Some(p) = &results {
                bop::write_results(p, &rows).map_err(|e| Failure::Runtime(e.into()))?;
            }
            write_report(report.as_deref(), &rep)?;
            if let Some(p) = &plot {
                eval::plot::write(&rep, p).map_err(eval_failure)?;
            }
            eprintln!(
                "eval: {} frames, {} with gt, {} with pose; ADD-S {:.2} %, ADD {:.2} %, sym-ADD {:.2} %, {} wrong ({} by sym-ADD), {} losses, {} symmetry jumps, track p50 {:.1} ms, register p50 {:.1} ms",
                rep.frames,
                rep.frames_with_gt,
                rep.frames_with_pose,
                rep.adds_accuracy * 100.0,
                rep.add_accuracy * 100.0,
                rep.sym_add_accuracy * 100.0,
                rep.wrong_pose_frames,
                rep.sym_wrong_pose_frames,
                rep.loss_events,
                rep.symmetry_jumps,
                rep.latency_ms["track"].p50.unwrap_or(f64::NAN),
                rep.latency_ms["register"].p50.unwrap_or(f64::NAN),
            );
            if let Some(rt) = &rep.realtime {
                eprintln!(
                    "eval --realtime ({}): {} frames processed, {} dropped; reads: ADD-S {:.2} % of {} with gt, {} wrong; result age p50 {:.0} ms, p95 {:.0} ms",
                    rt.cost_model,
                    rt.frames_processed,
                    rt.frames_dropped,
                    rt.adds_accuracy * 100.0,
                    rt.reads_with_gt,
                    rt.wrong_pose_reads,
                    rt.result_age_ms.p50.unwrap_or(f64::NAN),
                    rt.result_age_ms.p95.unwrap_or(f64::NAN),
                );
            }
        }
        Command::CheckConfig { file } => {
            let c = superpose::config::load(&file).map_err(|e| Failure::Input(e.into()))?;
            // ONNX stages: open every model and check its interface exactly as the daemon does
            // at start, so a wrong file is found before deployment, not on site.
            let stages = if c.pipeline.uses_onnx() {
                let (pose, segmenter, matcher) = superpose::assemble::stages(Some(&c))
                    .map_err(|e| Failure::Input(anyhow::anyhow!("{}: {e}", file.display())))?;
                format!(
                    ", models checked: segmenter {}, matcher {}, pose {}",
                    segmenter.name(),
                    matcher.name(),
                    pose.name()
                )
            } else {
                String::new()
            };
            println!(
                "{}: ok (camera {}, mesh {}, modbus {}, state {}{stages})",
                file.display(),
                match &c.camera.source {
                    superpose::config::CameraSource::V4l2(v) => format!(
                        "v4l2 {} {} + {} {}{}",
                        v.device,
                        v.format,
                        v.depth_device,
                        v.depth_format,
                        if v.depth_sensor.is_some() {
                            ", registered here"
                        } else {
                            ""
                        }
                    ),
                    superpose::config::CameraSource::Replay { scene_dir, .. } =>
                        format!("replay {}", scene_dir.display()),
                },
                c.parts
                    .iter()
                    .map(|p| if p.name.is_empty() {
                        p.object.mesh.display().to_string()
                    } else {
                        format!("{}: {}", p.name, p.object.mesh.display())
                    })
                    .collect::<Vec<_>>()
                    .join(", "),
                c.modbus.listen,
                c.state_dir.display()
            );
        }
        Command::Calibrate {
            reports,
            threshold,
            out,
        } => calibrate(&reports, threshold, out.as_deref())?,
        Command::Handeye {
            stations,
            mount,
            convention,
        } => handeye(&stations, &mount, &convention)?,
        Command::Cameras { dev } => {
            let found = superpose::camera::v4l2::list::list(&dev);
            print!("{}", superpose::camera::v4l2::list::report(&found));
        }
        Command::SceneInfo { dir } => {
            let scene = bop::Scene::open(&dir).map_err(|e| Failure::Input(e.into()))?;
            let ids = scene.image_ids();
            let with_gt = ids
                .iter()
                .filter(|i| scene.gt.get(i).is_some_and(|g| !g.is_empty()))
                .count();
            println!("scene       {} (id {})", dir.display(), scene.scene_id);
            println!("frames      {}", ids.len());
            println!("with gt     {with_gt}");
            if let (Some(first), Some(last)) = (ids.first(), ids.last()) {
                println!("image ids   {first}..{last}");
            }
        }
    }
    Ok(())
}

/// `superpose handeye`.
fn handeye(stations: &std::path::Path, mount: &str, convention: &str) -> Result<(), Failure> {
    use superpose::robot::Convention;
    use superpose::robot::handeye;
    use superpose::robot::{CameraMount, Mount};
    let input = |m: String| Failure::Input(anyhow::anyhow!(m));
    let mount = match mount {
        "eye-to-hand" => Mount::EyeToHand,
        "eye-in-hand" => Mount::EyeInHand,
        other => {
            return Err(input(format!(
                "--mount {other:?}: eye-to-hand or eye-in-hand"
            )));
        }
    };
    let convention = Convention::from_name(convention).ok_or_else(|| {
        input(format!(
            "--convention {convention:?}: quaternion, kuka_abc, fanuc_wpr, ur_rotvec or zyx_deg"
        ))
    })?;
    let list = handeye::read_stations(stations, convention).map_err(input)?;
    let cal = handeye::calibrate(mount, &list)
        .map_err(|e| input(format!("{}: {e}", stations.display())))?;
    let (what, iso) = match cal.camera {
        CameraMount::InBase(p) => ("the camera in the robot's base", *p.isometry()),
        CameraMount::InFlange(p) => ("the camera in the flange", *p.isometry()),
    };
    let t = iso.translation.vector * 1e3;
    let r = convention.fields(&iso.rotation);
    let r = &r[..convention.arity()];
    let list_of = |v: &[f64]| {
        v.iter()
            .map(|x| format!("{x:.6}"))
            .collect::<Vec<_>>()
            .join(", ")
    };
    println!(
        "# hand-eye: {} stations; the part pose each implies spreads {:.3} mm and {:.4}° (RMS)",
        cal.stations, cal.translation_rms_mm, cal.rotation_rms_deg
    );
    if !cal.rejected.is_empty() {
        let rows: Vec<String> = cal.rejected.iter().map(|i| (i + 1).to_string()).collect();
        println!(
            "# left out: station(s) {} of {} (they disagree with the others: a pose flipped onto a near-symmetry, or a flange pose from another station)",
            rows.join(", "),
            list.len()
        );
    }
    println!("# {what}");
    println!("[robot]");
    println!("convention = \"{}\"", convention.name());
    if mount == Mount::EyeInHand {
        println!("mount = \"{}\"", mount.name());
    }
    println!("camera_position_mm = [{}]", list_of(&[t.x, t.y, t.z]));
    println!("camera_rotation = [{}]", list_of(r));
    Ok(())
}
