//! State on disk (DESIGN.md section 8): the stored reference of the enrolled part.
//!
//! Layout of the state directory:
//!
//! ```text
//! DIR/reference.json            manifest: format, version, pose, intrinsics, file checksums
//! DIR/reference-<id>/image.png  the part on pure white (the paper's "segmented image")
//! DIR/reference-<id>/mask.png   its mask (255 inside)
//! ```
//!
//! Saving writes a new `reference-<id>/` folder (files fsynced, folder fsynced), then replaces
//! the manifest atomically (temporary file, fsync, rename, fsync of the directory), then
//! removes folders the manifest no longer names. A power cut at any point leaves the old
//! manifest with its complete folder, or the new one with its complete folder. Loading checks
//! the format, the version, every file's length and FNV-1a checksum, and the image sizes: a
//! corrupt or foreign reference is an error naming the file, and the caller ignores it.

use std::io::Write;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::atomic::write_atomic;
use crate::geometry::Intrinsics;
use crate::imaging::Mask;
pub use crate::reference::Reference;
use crate::reference::fnv1a64;

/// The manifest's `format` value.
pub const FORMAT: &str = "superpose-reference";
/// The manifest version this build reads and writes.
pub const VERSION: u32 = 1;
/// The manifest's file name in the state directory.
pub const MANIFEST: &str = "reference.json";

/// Why a stored reference cannot be used.
#[derive(Clone, Debug, Error)]
pub enum StateError {
    /// No reference is stored.
    #[error("{}: no stored reference", .0.display())]
    Missing(PathBuf),
    /// A file is unreadable, truncated, corrupt or not ours.
    #[error("{}: {reason}", path.display())]
    Corrupt {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// Writing failed (nothing was replaced).
    #[error("{}: cannot write: {reason}", path.display())]
    Write {
        /// The file or folder.
        path: PathBuf,
        /// Why.
        reason: String,
    },
}

#[derive(Serialize, Deserialize)]
struct Manifest {
    format: String,
    version: u32,
    dir: String,
    width: u32,
    height: u32,
    mask_area: usize,
    #[serde(rename = "cam_K", default, skip_serializing_if = "Option::is_none")]
    cam_k: Option<[f64; 9]>,
    #[serde(rename = "cam_R_m2c", default, skip_serializing_if = "Option::is_none")]
    cam_r: Option<[f64; 9]>,
    #[serde(rename = "cam_t_m2c", default, skip_serializing_if = "Option::is_none")]
    cam_t_mm: Option<[f64; 3]>,
    image: FileEntry,
    mask: FileEntry,
}

#[derive(Serialize, Deserialize)]
struct FileEntry {
    name: String,
    bytes: u64,
    fnv1a64: String,
}

fn write_err(path: &Path, e: &dyn std::fmt::Display) -> StateError {
    StateError::Write {
        path: path.into(),
        reason: e.to_string(),
    }
}

/// The reference store in a state directory.
#[derive(Clone, Debug)]
pub struct ReferenceStore {
    dir: PathBuf,
}

impl ReferenceStore {
    /// The store in `dir` (created when saving).
    pub fn new(dir: impl Into<PathBuf>) -> Self {
        ReferenceStore { dir: dir.into() }
    }

    /// The state directory.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    fn manifest_path(&self) -> PathBuf {
        self.dir.join(MANIFEST)
    }

    /// Loads the stored reference, checking everything before trusting it.
    pub fn load(&self) -> Result<Reference, StateError> {
        let mpath = self.manifest_path();
        let text = match std::fs::read(&mpath) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                return Err(StateError::Missing(mpath));
            }
            Err(e) => {
                return Err(StateError::Corrupt {
                    path: mpath,
                    reason: e.to_string(),
                });
            }
        };
        let corrupt = |path: &Path, reason: String| StateError::Corrupt {
            path: path.into(),
            reason,
        };
        let m: Manifest = serde_json::from_slice(&text).map_err(|e| {
            corrupt(
                &mpath,
                format!("not a superpose reference manifest ({e}); ignored"),
            )
        })?;
        if m.format != FORMAT {
            return Err(corrupt(
                &mpath,
                format!("format {:?}, expected {FORMAT:?}; ignored", m.format),
            ));
        }
        if m.version != VERSION {
            return Err(corrupt(
                &mpath,
                format!(
                    "version {} (this build reads {VERSION}); ignored",
                    m.version
                ),
            ));
        }
        if m.dir.contains(['/', '\\']) || m.dir.starts_with('.') || m.dir.is_empty() {
            return Err(corrupt(&mpath, format!("bad folder name {:?}", m.dir)));
        }
        let folder = self.dir.join(&m.dir);
        let read_checked = |entry: &FileEntry| -> Result<(PathBuf, Vec<u8>), StateError> {
            if entry.name.contains(['/', '\\']) || entry.name.starts_with('.') {
                return Err(corrupt(&mpath, format!("bad file name {:?}", entry.name)));
            }
            let p = folder.join(&entry.name);
            let bytes = std::fs::read(&p).map_err(|e| corrupt(&p, e.to_string()))?;
            if bytes.len() as u64 != entry.bytes {
                return Err(corrupt(
                    &p,
                    format!(
                        "{} bytes, the manifest says {} (truncated?)",
                        bytes.len(),
                        entry.bytes
                    ),
                ));
            }
            if format!("{:016x}", fnv1a64(&bytes)) != entry.fnv1a64 {
                return Err(corrupt(&p, "checksum does not match the manifest".into()));
            }
            Ok((p, bytes))
        };
        let (ipath, ibytes) = read_checked(&m.image)?;
        let (kpath, kbytes) = read_checked(&m.mask)?;
        let image = image::load_from_memory(&ibytes)
            .map_err(|e| corrupt(&ipath, e.to_string()))?
            .to_rgb8();
        let mimg = image::load_from_memory(&kbytes)
            .map_err(|e| corrupt(&kpath, e.to_string()))?
            .to_luma8();
        for (p, w, h) in [
            (&ipath, image.width(), image.height()),
            (&kpath, mimg.width(), mimg.height()),
        ] {
            if (w, h) != (m.width, m.height) {
                return Err(corrupt(
                    p,
                    format!("{w}×{h}, the manifest says {}×{}", m.width, m.height),
                ));
            }
        }
        let mask = Mask {
            width: m.width,
            height: m.height,
            data: mimg.as_raw().iter().map(|&v| v > 0).collect(),
        };
        if mask.count() != m.mask_area || m.mask_area == 0 {
            return Err(corrupt(
                &kpath,
                format!(
                    "{} pixels inside, the manifest says {}",
                    mask.count(),
                    m.mask_area
                ),
            ));
        }
        let intrinsics = m.cam_k.map(|k| Intrinsics::from_k(&k, m.width, m.height));
        if intrinsics.is_some_and(|k| !k.is_valid()) {
            return Err(corrupt(&mpath, "cam_K is not a valid camera".into()));
        }
        let pose = match (m.cam_r, m.cam_t_mm) {
            (Some(r), Some(t)) => {
                if !r.iter().chain(&t).all(|v| v.is_finite()) {
                    return Err(corrupt(&mpath, "pose is not finite".into()));
                }
                Some(crate::bop::pose_from_bop(&r, &t))
            }
            _ => None,
        };
        Ok(Reference::new(image, mask, pose, intrinsics))
    }

    /// Stores `reference`, replacing the previous one atomically. On any failure (read-only
    /// or full file system, no permission, the manifest's name taken by a folder) the error
    /// names the path, the new folder is removed again, and the previous reference is left as
    /// it was.
    pub fn save(&self, reference: &Reference) -> Result<(), StateError> {
        std::fs::create_dir_all(&self.dir).map_err(|e| write_err(&self.dir, &e))?;
        let name = format!("reference-{}-{}", unix_ms(), std::process::id());
        let folder = self.dir.join(&name);
        std::fs::create_dir(&folder).map_err(|e| write_err(&folder, &e))?;
        match self.write_reference(&folder, &name, reference) {
            Ok(()) => {
                self.collect_garbage(Some(&name));
                Ok(())
            }
            Err(e) => {
                let _ = std::fs::remove_dir_all(&folder);
                Err(e)
            }
        }
    }

    /// Writes the files of `reference` into its new `folder`, then the manifest naming it.
    fn write_reference(
        &self,
        folder: &Path,
        name: &str,
        reference: &Reference,
    ) -> Result<(), StateError> {
        let encode = |img: image::DynamicImage| -> Vec<u8> {
            let mut out = std::io::Cursor::new(Vec::new());
            img.write_to(&mut out, image::ImageFormat::Png)
                .expect("PNG encoding into memory cannot fail");
            out.into_inner()
        };
        let mask_img = image::GrayImage::from_raw(
            reference.mask().width,
            reference.mask().height,
            reference
                .mask()
                .data
                .iter()
                .map(|&b| if b { 255 } else { 0 })
                .collect(),
        )
        .expect("mask size matches");
        let files = [
            ("image.png", encode(reference.image().clone().into())),
            ("mask.png", encode(mask_img.into())),
        ];
        let mut entries = Vec::new();
        for (file, bytes) in &files {
            let p = folder.join(file);
            let mut f = std::fs::File::create(&p).map_err(|e| write_err(&p, &e))?;
            f.write_all(bytes)
                .and_then(|_| f.sync_all())
                .map_err(|e| write_err(&p, &e))?;
            entries.push(FileEntry {
                name: file.to_string(),
                bytes: bytes.len() as u64,
                fnv1a64: format!("{:016x}", fnv1a64(bytes)),
            });
        }
        if let Ok(d) = std::fs::File::open(folder) {
            let _ = d.sync_all();
        }
        let mask_entry = entries.pop().expect("two files");
        let image_entry = entries.pop().expect("two files");
        let manifest = Manifest {
            format: FORMAT.into(),
            version: VERSION,
            dir: name.to_string(),
            width: reference.mask().width,
            height: reference.mask().height,
            mask_area: reference.mask().count(),
            cam_k: reference.intrinsics().map(|k| k.to_k()),
            cam_r: reference.pose().map(|p| crate::bop::pose_to_bop(&p).0),
            cam_t_mm: reference.pose().map(|p| crate::bop::pose_to_bop(&p).1),
            image: image_entry,
            mask: mask_entry,
        };
        let json = serde_json::to_vec_pretty(&manifest).expect("manifest serialises");
        let mpath = self.manifest_path();
        write_atomic(&mpath, &json).map_err(|e| write_err(&mpath, &e))
    }

    /// Forgets the stored reference (the manifest goes first, then the folders).
    pub fn forget(&self) -> Result<(), StateError> {
        let mpath = self.manifest_path();
        match std::fs::remove_file(&mpath) {
            Ok(()) => {}
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            Err(e) => {
                return Err(StateError::Write {
                    path: mpath,
                    reason: e.to_string(),
                });
            }
        }
        if let Ok(d) = std::fs::File::open(&self.dir) {
            let _ = d.sync_all();
        }
        self.collect_garbage(None);
        Ok(())
    }

    /// Removes `reference-*` folders other than `keep` (best effort: leftovers of an
    /// interrupted save or of replaced references).
    fn collect_garbage(&self, keep: Option<&str>) {
        let Ok(entries) = std::fs::read_dir(&self.dir) else {
            return;
        };
        for e in entries.flatten() {
            let name = e.file_name().to_string_lossy().into_owned();
            if name.starts_with("reference-") && Some(name.as_str()) != keep {
                let _ = std::fs::remove_dir_all(e.path());
            }
        }
    }
}

/// Milliseconds since the Unix epoch, now (what the state's and the snapshots' folder names
/// are stamped with).
pub fn unix_ms() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_millis() as u64)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::PoseCo;
    use crate::reference::WHITE;
    use nalgebra::{UnitQuaternion, Vector3};

    fn sample() -> Reference {
        let k = Intrinsics::new(600.0, 600.0, 32.0, 24.0, 64, 48);
        let mut mask = Mask::new(64, 48);
        for y in 10..30 {
            for x in 20..40 {
                mask.data[y * 64 + x] = true;
            }
        }
        let color = image::RgbImage::from_pixel(64, 48, image::Rgb([10, 120, 200]));
        let pose = PoseCo::from_parts(
            UnitQuaternion::from_euler_angles(0.3, -0.2, 1.0),
            Vector3::new(0.01, -0.02, 0.45),
        );
        Reference::from_frame(&color, &mask, pose, k)
    }

    #[test]
    fn save_then_load_round_trips() {
        let dir = tempfile::tempdir().unwrap();
        let store = ReferenceStore::new(dir.path());
        let r = sample();
        store.save(&r).unwrap();
        let back = store.load().unwrap();
        assert_eq!(back.mask(), r.mask());
        assert_eq!(back.image(), r.image());
        assert_eq!(back.image().get_pixel(0, 0), &WHITE);
        let (p, q) = (back.pose().unwrap(), r.pose().unwrap());
        assert!((p.translation() - q.translation()).norm() < 1e-9);
        assert!(p.rotation().angle_to(&q.rotation()) < 1e-9);
        // A second save replaces the first and leaves one folder.
        store.save(&r).unwrap();
        let folders = std::fs::read_dir(dir.path())
            .unwrap()
            .filter(|e| {
                e.as_ref()
                    .unwrap()
                    .file_name()
                    .to_string_lossy()
                    .starts_with("reference-")
            })
            .count();
        assert_eq!(folders, 1);
        store.forget().unwrap();
        assert!(matches!(store.load(), Err(StateError::Missing(_))));
    }

    #[test]
    fn corrupt_and_foreign_files_are_refused_with_the_file_named() {
        let dir = tempfile::tempdir().unwrap();
        let store = ReferenceStore::new(dir.path());
        store.save(&sample()).unwrap();
        let mpath = dir.path().join(MANIFEST);
        let text = std::fs::read_to_string(&mpath).unwrap();
        let m: serde_json::Value = serde_json::from_str(&text).unwrap();
        let folder = dir.path().join(m["dir"].as_str().unwrap());
        // A flipped byte in the image.
        let img = folder.join("image.png");
        let mut bytes = std::fs::read(&img).unwrap();
        let i = bytes.len() / 2;
        bytes[i] ^= 0x55;
        std::fs::write(&img, &bytes).unwrap();
        let e = store.load().unwrap_err().to_string();
        assert!(e.contains("image.png") && e.contains("checksum"), "{e}");
        // A foreign JSON file.
        std::fs::write(&mpath, br#"{"format": "something-else", "version": 1}"#).unwrap();
        let e = store.load().unwrap_err().to_string();
        assert!(e.contains("reference.json"), "{e}");
        std::fs::write(&mpath, b"\x89PNG not json").unwrap();
        assert!(store.load().unwrap_err().to_string().contains("ignored"));
    }
}
