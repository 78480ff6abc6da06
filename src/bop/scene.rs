//! BOP scene folders and `models_info.json`.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Duration;

use nalgebra::{Isometry3, Matrix4, Point3, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize, de::DeserializeOwned};

use super::BopError;
use crate::atomic::write_atomic;
use crate::frame::RgbdFrame;
use crate::geometry::{Intrinsics, PoseCo};
use crate::imaging::{self, DepthImage, Mask};
use crate::mesh::Mesh;
use crate::mesh::symmetry::SymmetryGroup;

/// Frame rate assumed for time stamps: BOP stores none; hw_sim writes 30 fps sequences.
pub const ASSUMED_FPS: f64 = 30.0;

/// One entry of `scene_camera.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CameraEntry {
    /// Row-major K.
    #[serde(rename = "cam_K")]
    pub cam_k: [f64; 9],
    /// Millimetres per unit of the depth PNG.
    pub depth_scale: f64,
    /// World-to-camera rotation, when the dataset has it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[serde(rename = "cam_R_w2c")]
    pub cam_r_w2c: Option<[f64; 9]>,
    /// World-to-camera translation in mm, when the dataset has it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[serde(rename = "cam_t_w2c")]
    pub cam_t_w2c: Option<[f64; 3]>,
    /// superpose's own key: how far the depth's outlines may lie from the colour's, colour
    /// pixels ([`RgbdFrame::depth_edge_px`]: depth registered to colour on the host);
    /// absent for depth measured or rendered in the colour view.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub depth_edge_px: Option<f64>,
    /// superpose's own key: the depth's noise, σ in metres at 1 m growing with z²
    /// ([`RgbdFrame::depth_sigma_per_m2`]); absent where not declared.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub depth_sigma_per_m2: Option<f64>,
}

/// One ground-truth object instance of `scene_gt.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GtEntry {
    /// Object id (`models/obj_<id>.ply`).
    pub obj_id: u32,
    /// Row-major model-to-camera rotation.
    #[serde(rename = "cam_R_m2c")]
    pub cam_r_m2c: [f64; 9],
    /// Model-to-camera translation, mm.
    #[serde(rename = "cam_t_m2c")]
    pub cam_t_m2c: [f64; 3],
}

impl GtEntry {
    /// From an object-to-camera pose in metres.
    pub fn from_pose(obj_id: u32, pose: &PoseCo) -> Self {
        let (cam_r_m2c, cam_t_m2c) = super::pose_to_bop(pose);
        GtEntry {
            obj_id,
            cam_r_m2c,
            cam_t_m2c,
        }
    }

    /// The object-to-camera pose in metres.
    pub fn pose(&self) -> PoseCo {
        super::pose_from_bop(&self.cam_r_m2c, &self.cam_t_m2c)
    }
}

/// One entry of `scene_gt_info.json`, parallel to the `scene_gt.json` list of the same image.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GtInfo {
    /// Box of the whole projected silhouette `[x, y, w, h]` (may reach outside the image).
    pub bbox_obj: [i64; 4],
    /// Box of the visible part `[x, y, w, h]`; `[-1, -1, -1, -1]` when nothing is visible.
    pub bbox_visib: [i64; 4],
    /// Pixels of the whole silhouette.
    pub px_count_all: u64,
    /// Pixels of the silhouette inside the image with a valid depth.
    pub px_count_valid: u64,
    /// Pixels of the silhouette that are visible (not occluded, inside the image).
    pub px_count_visib: u64,
    /// `px_count_visib / px_count_all`.
    pub visib_fract: f64,
}

/// A continuous rotational symmetry of `models_info.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ContinuousSymmetry {
    /// Unit axis in the model frame.
    pub axis: [f64; 3],
    /// A point on the axis, mm.
    pub offset: [f64; 3],
}

/// One entry of `models_info.json` (lengths in mm).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ModelInfo {
    /// Largest distance between two surface points, mm.
    pub diameter: f64,
    /// Bounding box minimum x, mm.
    pub min_x: f64,
    /// Bounding box minimum y, mm.
    pub min_y: f64,
    /// Bounding box minimum z, mm.
    pub min_z: f64,
    /// Bounding box size x, mm.
    pub size_x: f64,
    /// Bounding box size y, mm.
    pub size_y: f64,
    /// Bounding box size z, mm.
    pub size_z: f64,
    /// Discrete symmetries as row-major 4×4 transforms (translation in mm), identity excluded.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub symmetries_discrete: Vec<[f64; 16]>,
    /// Continuous symmetries.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub symmetries_continuous: Vec<ContinuousSymmetry>,
}

impl ModelInfo {
    /// The symmetry group its `symmetries_continuous` / `symmetries_discrete` declare (4×4
    /// row-major transforms, translations in mm), in metres. With both (a cylinder whose ends
    /// are alike, as BOP declares it), every sampled turn with and without each discrete one.
    pub fn symmetry_group(&self) -> SymmetryGroup {
        let discrete: Vec<Isometry3<f64>> = self
            .symmetries_discrete
            .iter()
            .map(|m| {
                let mut mat = Matrix4::from_row_slice(m);
                for r in 0..3 {
                    mat[(r, 3)] /= 1000.0;
                }
                let rot = crate::geometry::so3::orthonormalize(
                    &mat.fixed_view::<3, 3>(0, 0).into_owned(),
                );
                Isometry3::from_parts(
                    Translation3::new(mat[(0, 3)], mat[(1, 3)], mat[(2, 3)]),
                    UnitQuaternion::from_rotation_matrix(&rot),
                )
            })
            .collect();
        if let Some(c) = self.symmetries_continuous.first() {
            let axis = Vector3::from(c.axis);
            let turns =
                SymmetryGroup::continuous(axis, Point3::from(Vector3::from(c.offset) / 1000.0));
            if discrete.is_empty() {
                return turns;
            }
            let mut transforms = turns.transforms.clone();
            for d in &discrete {
                transforms.extend(turns.transforms.iter().map(|t| t * d));
            }
            return SymmetryGroup {
                description: format!(
                    "{} and {} discrete transforms (BOP models_info)",
                    turns.description,
                    discrete.len()
                ),
                transforms,
                axis: turns.axis,
            };
        }
        if discrete.is_empty() {
            return SymmetryGroup::none();
        }
        let transforms: Vec<_> = std::iter::once(Isometry3::identity())
            .chain(discrete)
            .collect();
        let description = format!("{} discrete transforms (BOP models_info)", transforms.len());
        SymmetryGroup::from_transforms(transforms, description)
    }

    /// Diameter and bounding box of a mesh; symmetries are left for the caller to fill.
    pub fn from_mesh(mesh: &Mesh) -> Self {
        let (lo, hi) = mesh.bbox();
        let mm = |v: f64| v * 1000.0;
        ModelInfo {
            diameter: mm(mesh.diameter()),
            min_x: mm(lo.x),
            min_y: mm(lo.y),
            min_z: mm(lo.z),
            size_x: mm(hi.x - lo.x),
            size_y: mm(hi.y - lo.y),
            size_z: mm(hi.z - lo.z),
            symmetries_discrete: Vec::new(),
            symmetries_continuous: Vec::new(),
        }
    }

    /// Diameter in metres.
    pub fn diameter_m(&self) -> f64 {
        self.diameter / 1000.0
    }
}

fn read_json<T: DeserializeOwned>(path: &Path) -> Result<T, BopError> {
    let text = std::fs::read_to_string(path).map_err(|e| BopError::io(path, e))?;
    serde_json::from_str(&text).map_err(|e| BopError::format(path, e.to_string()))
}

fn write_json<T: Serialize>(path: &Path, value: &T) -> Result<(), BopError> {
    let mut bytes = serde_json::to_vec_pretty(value).expect("BOP types serialise");
    bytes.push(b'\n');
    write_atomic(path, &bytes).map_err(|e| BopError::io(path, e))
}

/// Reads `models_info.json`.
pub fn read_models_info(path: &Path) -> Result<BTreeMap<u32, ModelInfo>, BopError> {
    read_json(path)
}

/// Writes `models_info.json` atomically.
pub fn write_models_info(path: &Path, info: &BTreeMap<u32, ModelInfo>) -> Result<(), BopError> {
    write_json(path, info)
}

/// One BOP scene folder, e.g. `DATASET/test/000001`.
#[derive(Clone, Debug)]
pub struct Scene {
    /// The scene folder.
    pub dir: PathBuf,
    /// Scene id (the folder name).
    pub scene_id: u32,
    /// `scene_camera.json` by image id.
    pub cameras: BTreeMap<u32, CameraEntry>,
    /// `scene_gt.json` by image id (empty for datasets without ground truth).
    pub gt: BTreeMap<u32, Vec<GtEntry>>,
    /// `scene_gt_info.json` by image id (empty when absent).
    pub gt_info: BTreeMap<u32, Vec<GtInfo>>,
}

impl Scene {
    /// Path of a scene folder inside a dataset.
    pub fn path(dataset: &Path, split: &str, scene_id: u32) -> PathBuf {
        dataset.join(split).join(format!("{scene_id:06}"))
    }

    /// Opens a scene folder: `scene_camera.json` is required, `scene_gt.json` and
    /// `scene_gt_info.json` are read when present.
    pub fn open(dir: &Path) -> Result<Scene, BopError> {
        let scene_id = dir
            .file_name()
            .and_then(|n| n.to_str())
            .and_then(|n| n.parse().ok())
            .ok_or_else(|| {
                BopError::format(dir, "scene folder name is not a number like 000001")
            })?;
        let cameras: BTreeMap<u32, CameraEntry> = read_json(&dir.join("scene_camera.json"))?;
        let optional = |name: &str| -> Result<Option<PathBuf>, BopError> {
            let p = dir.join(name);
            Ok(p.exists().then_some(p))
        };
        let gt = match optional("scene_gt.json")? {
            Some(p) => read_json(&p)?,
            None => BTreeMap::new(),
        };
        let gt_info: BTreeMap<u32, Vec<GtInfo>> = match optional("scene_gt_info.json")? {
            Some(p) => read_json(&p)?,
            None => BTreeMap::new(),
        };
        for (im, infos) in &gt_info {
            let n = gt.get(im).map_or(0, Vec::len);
            if infos.len() != n {
                return Err(BopError::format(
                    &dir.join("scene_gt_info.json"),
                    format!("image {im}: {} entries, scene_gt.json has {n}", infos.len()),
                ));
            }
        }
        Ok(Scene {
            dir: dir.to_path_buf(),
            scene_id,
            cameras,
            gt,
            gt_info,
        })
    }

    /// Image ids in increasing order.
    pub fn image_ids(&self) -> Vec<u32> {
        self.cameras.keys().copied().collect()
    }

    fn image_path(&self, folder: &str, im_id: u32) -> PathBuf {
        // Colour may be PNG or JPEG (some BOP datasets ship .jpg); depth is always PNG.
        let png = self.dir.join(folder).join(format!("{im_id:06}.png"));
        let jpg = png.with_extension("jpg");
        if folder != "depth" && !png.exists() && jpg.exists() {
            return jpg;
        }
        png
    }

    /// Reads the colour and depth images of one frame (depth converted to metres with the
    /// frame's `depth_scale`). The time stamp assumes [`ASSUMED_FPS`].
    pub fn read_frame(&self, im_id: u32) -> Result<RgbdFrame, BopError> {
        let cam = self.cameras.get(&im_id).ok_or_else(|| {
            BopError::format(
                &self.dir.join("scene_camera.json"),
                format!("no entry for image {im_id}"),
            )
        })?;
        let rgb_path = self.image_path("rgb", im_id);
        let color = imaging::read_rgb(&rgb_path)?;
        let depth_path = self.image_path("depth", im_id);
        let depth = DepthImage::read_png(&depth_path, cam.depth_scale / 1000.0)?;
        if (depth.width, depth.height) != color.dimensions() {
            return Err(BopError::format(
                &depth_path,
                format!(
                    "depth is {}×{} but colour is {}×{}",
                    depth.width,
                    depth.height,
                    color.width(),
                    color.height()
                ),
            ));
        }
        let intrinsics = Intrinsics::from_k(&cam.cam_k, depth.width, depth.height);
        if !intrinsics.is_valid() {
            return Err(BopError::format(
                &self.dir.join("scene_camera.json"),
                format!("image {im_id}: cam_K is not a valid camera matrix"),
            ));
        }
        // superpose's own keys, 0 when absent.
        let declared = |key: &str, v: Option<f64>, max: f64, unit: &str| match v {
            None => Ok(0.0),
            Some(v) if v.is_finite() && (0.0..=max).contains(&v) => Ok(v as f32),
            Some(v) => Err(BopError::format(
                &self.dir.join("scene_camera.json"),
                format!("image {im_id}: {key} {v} is not within 0-{max} {unit}"),
            )),
        };
        let depth_edge_px = declared("depth_edge_px", cam.depth_edge_px, 16.0, "pixels")?;
        let depth_sigma_per_m2 = declared("depth_sigma_per_m2", cam.depth_sigma_per_m2, 0.05, "m")?;
        Ok(RgbdFrame {
            seq: im_id as u64,
            stamp: Duration::from_secs_f64(im_id as f64 / ASSUMED_FPS),
            color,
            depth,
            intrinsics,
            depth_edge_px,
            depth_sigma_per_m2,
        })
    }

    /// Ground truth of `obj_id` in image `im_id`: its index in the image's list and its pose.
    /// Takes the first instance when there are several.
    pub fn gt_of(&self, im_id: u32, obj_id: u32) -> Option<(usize, PoseCo)> {
        let list = self.gt.get(&im_id)?;
        let i = list.iter().position(|g| g.obj_id == obj_id)?;
        Some((i, list[i].pose()))
    }

    /// `visib_fract` of ground-truth instance `gt_index` of image `im_id`, if recorded.
    pub fn visib_fract(&self, im_id: u32, gt_index: usize) -> Option<f64> {
        self.gt_info
            .get(&im_id)?
            .get(gt_index)
            .map(|i| i.visib_fract)
    }

    /// The visible mask of ground-truth instance `gt_index` of image `im_id`.
    pub fn read_mask_visib(&self, im_id: u32, gt_index: usize) -> Result<Mask, BopError> {
        let p = self
            .dir
            .join("mask_visib")
            .join(format!("{im_id:06}_{gt_index:06}.png"));
        Ok(Mask::read_png(&p)?)
    }
}

/// Per-instance data of one written frame.
pub struct GtInstance<'a> {
    /// Pose and object id.
    pub gt: GtEntry,
    /// Statistics.
    pub info: GtInfo,
    /// Whole silhouette (BOP `mask/`).
    pub mask: &'a Mask,
    /// Visible part (BOP `mask_visib/`).
    pub mask_visib: &'a Mask,
}

/// Writes a BOP scene folder frame by frame; [`SceneWriter::finish`] writes the JSON files.
pub struct SceneWriter {
    dir: PathBuf,
    depth_scale_mm: f64,
    cameras: BTreeMap<u32, CameraEntry>,
    gt: BTreeMap<u32, Vec<GtEntry>>,
    gt_info: BTreeMap<u32, Vec<GtInfo>>,
}

impl SceneWriter {
    /// Creates `dataset/split/<scene_id:06>/` with its image folders. Depth PNGs are written in
    /// units of `depth_scale_mm` millimetres (0.1 keeps sub-millimetre detail up to 6.5 m).
    pub fn create(
        dataset: &Path,
        split: &str,
        scene_id: u32,
        depth_scale_mm: f64,
    ) -> Result<SceneWriter, BopError> {
        let dir = Scene::path(dataset, split, scene_id);
        for sub in ["rgb", "depth", "mask", "mask_visib"] {
            let p = dir.join(sub);
            std::fs::create_dir_all(&p).map_err(|e| BopError::io(&p, e))?;
        }
        Ok(SceneWriter {
            dir,
            depth_scale_mm,
            cameras: BTreeMap::new(),
            gt: BTreeMap::new(),
            gt_info: BTreeMap::new(),
        })
    }

    /// The scene folder.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// Writes one frame's images and records its camera and ground truth.
    pub fn write_frame(
        &mut self,
        im_id: u32,
        frame: &RgbdFrame,
        instances: &[GtInstance<'_>],
    ) -> Result<(), BopError> {
        let name = format!("{im_id:06}.png");
        imaging::write_rgb(&frame.color, &self.dir.join("rgb").join(&name))?;
        frame.depth.write_png(
            &self.dir.join("depth").join(&name),
            self.depth_scale_mm / 1000.0,
        )?;
        for (i, inst) in instances.iter().enumerate() {
            let mname = format!("{im_id:06}_{i:06}.png");
            inst.mask.write_png(&self.dir.join("mask").join(&mname))?;
            inst.mask_visib
                .write_png(&self.dir.join("mask_visib").join(&mname))?;
        }
        self.cameras.insert(
            im_id,
            CameraEntry {
                cam_k: frame.intrinsics.to_k(),
                depth_scale: self.depth_scale_mm,
                cam_r_w2c: None,
                cam_t_w2c: None,
                depth_edge_px: (frame.depth_edge_px > 0.0)
                    .then(|| (frame.depth_edge_px as f64 * 1000.0).round() / 1000.0),
                depth_sigma_per_m2: (frame.depth_sigma_per_m2 > 0.0)
                    .then(|| (frame.depth_sigma_per_m2 as f64 * 1e6).round() / 1e6),
            },
        );
        self.gt
            .insert(im_id, instances.iter().map(|i| i.gt.clone()).collect());
        self.gt_info
            .insert(im_id, instances.iter().map(|i| i.info.clone()).collect());
        Ok(())
    }

    /// Writes `scene_camera.json`, `scene_gt.json` and `scene_gt_info.json`.
    pub fn finish(self) -> Result<PathBuf, BopError> {
        write_json(&self.dir.join("scene_camera.json"), &self.cameras)?;
        write_json(&self.dir.join("scene_gt.json"), &self.gt)?;
        write_json(&self.dir.join("scene_gt_info.json"), &self.gt_info)?;
        Ok(self.dir)
    }
}
