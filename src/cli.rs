//! Command-line interface (DESIGN.md section 3). Subcommands land here as the pipeline grows;
//! each one is a thin call into the library.

use std::path::PathBuf;

use clap::{Parser, Subcommand};
use superpose::bop;
use superpose::mesh::{self, Units};

/// Why a command failed: bad input (exit 2) or a runtime failure (exit 1).
pub enum Failure {
    /// Usage, configuration or input file error.
    Input(anyhow::Error),
    /// Something failed while running.
    #[allow(dead_code)]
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
    /// Summarises a BOP scene folder (frames, ground truth, visibility).
    SceneInfo {
        /// A scene folder such as DATASET/test/000001.
        dir: PathBuf,
    },
}

pub fn run(cli: Cli) -> Result<(), Failure> {
    match cli.command {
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
                "appearance  normals: {}, vertex colours: {}, texture: {}",
                m.normals.is_some(),
                m.colors.is_some(),
                m.materials.iter().any(|x| x.texture.is_some())
            );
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
