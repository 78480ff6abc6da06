//! The enrolled part as the stages use it: its segmented image (the part on pure white, the
//! paper's "segmented image"), its mask, and the pose and camera it was taken with. It sits
//! low, beside the frame, so the matchers depend on it and not on the state directory
//! (the state module stores and loads it).

use std::path::{Path, PathBuf};

use thiserror::Error;

use crate::geometry::{Intrinsics, PoseCo};
use crate::imaging::{self, Mask};

/// A user-made segmented image that cannot be the reference (unreadable, or not the part on
/// white).
#[derive(Debug, Error)]
#[error("{}: {reason}", path.display())]
pub struct ReferenceImageError {
    /// The image file.
    pub path: PathBuf,
    /// What is wrong.
    pub reason: String,
}

/// The enrolled part as the pipeline uses it. Made whole and never changed (a new enrollment
/// is a new reference), so its fingerprint is taken once.
#[derive(Clone, Debug)]
pub struct Reference {
    image: image::RgbImage,
    mask: Mask,
    pose: Option<PoseCo>,
    intrinsics: Option<Intrinsics>,
    fingerprint: u64,
}

impl Reference {
    /// The reference from its parts (`image` and `mask` of one size).
    pub fn new(
        image: image::RgbImage,
        mask: Mask,
        pose: Option<PoseCo>,
        intrinsics: Option<Intrinsics>,
    ) -> Reference {
        let fingerprint = fingerprint(&image, &mask);
        Reference {
            image,
            mask,
            pose,
            intrinsics,
            fingerprint,
        }
    }

    /// The part on pure white, the size of the camera image it was taken from.
    pub fn image(&self) -> &image::RgbImage {
        &self.image
    }

    /// The part's pixels.
    pub fn mask(&self) -> &Mask {
        &self.mask
    }

    /// Its pose at enrollment (absent for a user-made segmented image).
    pub fn pose(&self) -> Option<PoseCo> {
        self.pose
    }

    /// The camera it was taken with (absent for a user-made segmented image).
    pub fn intrinsics(&self) -> Option<Intrinsics> {
        self.intrinsics
    }

    /// A fingerprint of the reference (its mask, its image and their sizes): matchers key
    /// what they prepared from a reference on it, so a new enrollment is never matched with
    /// the old one's features.
    pub fn fingerprint(&self) -> u64 {
        self.fingerprint
    }

    /// The reference from a frame's colour image and the part's mask: the part on white.
    pub fn from_frame(
        color: &image::RgbImage,
        mask: &Mask,
        pose: PoseCo,
        intrinsics: Intrinsics,
    ) -> Reference {
        let mut image = image::RgbImage::from_pixel(color.width(), color.height(), WHITE);
        for (i, p) in image.pixels_mut().enumerate() {
            if mask.data[i] {
                *p = color.as_raw()[3 * i..3 * i + 3]
                    .try_into()
                    .map(image::Rgb)
                    .expect("three channels");
            }
        }
        Reference::new(image, mask.clone(), Some(pose), Some(intrinsics))
    }

    /// A user-made segmented image on white (`[enroll] reference`): the part is every pixel
    /// that is not near-white.
    pub fn from_segmented_image(path: &Path) -> Result<Reference, ReferenceImageError> {
        let image = imaging::read_rgb(path).map_err(|e| ReferenceImageError {
            path: path.into(),
            reason: e.to_string(),
        })?;
        let mut mask = Mask::new(image.width(), image.height());
        for (i, p) in image.pixels().enumerate() {
            mask.data[i] = p.0.iter().any(|&c| c < 235);
        }
        let n = mask.count();
        if n < 50 {
            return Err(ReferenceImageError {
                path: path.into(),
                reason: format!(
                    "only {n} pixels are not white: expected the part on a white background"
                ),
            });
        }
        Ok(Reference::new(image, mask, None, None))
    }
}

pub(crate) const WHITE: image::Rgb<u8> = image::Rgb([255, 255, 255]);

/// The fingerprint of a mask and an image (their sizes and contents, hashed a word at a time
/// in four independent lanes, eight mask pixels or eight image bytes per word, so that the
/// lanes' multiplications overlap: 0.07 ms at 640×480, where one chain with the mask packed
/// to bits took 0.5 ms and FNV-1a byte by byte 3 ms). Taken once per reference.
fn fingerprint(image: &image::RgbImage, mask: &Mask) -> u64 {
    let mut lanes = [0, 1, 2, 3].map(|k| FNV_OFFSET ^ k);
    let sizes = [mask.width, mask.height, image.width(), 0].map(u64::from);
    mix_words(&mut lanes, sizes);
    mix_blocks(&mut lanes, &mask.data, |b| b as u8, 2);
    mix_blocks(&mut lanes, image.as_raw(), |b| b, 0);
    lanes.into_iter().fold(FNV_OFFSET, step)
}

/// FNV-1a, 64 bit: catches truncated and altered files (not an adversary).
pub(crate) fn fnv1a64(bytes: &[u8]) -> u64 {
    bytes
        .iter()
        .fold(FNV_OFFSET, |h, &b| (h ^ b as u64).wrapping_mul(FNV_PRIME))
}

/// `items` as bytes (`byte` of each) into the fingerprint's four lanes, 32 bytes at a time (a
/// little-endian word each), the last block padded with `pad`.
#[inline(always)]
fn mix_blocks<T: Copy>(lanes: &mut [u64; 4], items: &[T], byte: impl Fn(T) -> u8, pad: u8) {
    let mut blocks = items.chunks_exact(32);
    for block in &mut blocks {
        mix(lanes, &std::array::from_fn(|i| byte(block[i])));
    }
    let rest = blocks.remainder();
    mix(
        lanes,
        &std::array::from_fn(|i| rest.get(i).map_or(pad, |&b| byte(b))),
    );
}

/// 32 bytes into the fingerprint's four lanes, a little-endian word each.
fn mix(lanes: &mut [u64; 4], bytes: &[u8; 32]) {
    mix_words(
        lanes,
        std::array::from_fn(|k| u64::from_le_bytes(std::array::from_fn(|i| bytes[8 * k + i]))),
    );
}

/// A word into each of the fingerprint's lanes.
fn mix_words(lanes: &mut [u64; 4], words: [u64; 4]) {
    for (h, w) in lanes.iter_mut().zip(words) {
        *h = step(*h, w);
    }
}

/// The fingerprint's step: FNV-1a's on a word, rotated so that the high bits feed back.
fn step(h: u64, w: u64) -> u64 {
    (h ^ w).wrapping_mul(FNV_PRIME).rotate_left(23)
}

/// FNV-1a's 64-bit offset basis and prime (also the fingerprint's mixing constants).
const FNV_OFFSET: u64 = 0xcbf2_9ce4_8422_2325;
const FNV_PRIME: u64 = 0x0000_0100_0000_01b3;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_fingerprint_sees_one_pixel_of_the_mask_or_the_image_change() {
        let k = Intrinsics::new(600.0, 600.0, 32.0, 24.0, 64, 48);
        let mut mask = Mask::new(64, 48);
        mask.data[700..900].iter_mut().for_each(|b| *b = true);
        let color = image::RgbImage::from_pixel(64, 48, image::Rgb([10, 120, 200]));
        let r = Reference::from_frame(&color, &mask, PoseCo::identity(), k);
        let mut mask_changed = mask.clone();
        mask_changed.data[901] = true;
        let other_mask = Reference::new(r.image().clone(), mask_changed, r.pose(), r.intrinsics());
        let mut image_changed = r.image().clone();
        image_changed.as_mut()[3 * 64 * 48 - 1] ^= 1;
        let other_image = Reference::new(image_changed, mask.clone(), r.pose(), r.intrinsics());
        let keys = [&r, &other_mask, &other_image].map(Reference::fingerprint);
        assert_eq!(r.fingerprint(), r.clone().fingerprint());
        let again = Reference::new(r.image().clone(), mask, None, None);
        assert_eq!(r.fingerprint(), again.fingerprint());
        assert!(
            keys[0] != keys[1] && keys[0] != keys[2] && keys[1] != keys[2],
            "{keys:?}"
        );
    }

    #[test]
    fn a_segmented_image_on_white_becomes_a_reference() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("part.png");
        let mut mask = Mask::new(64, 48);
        for y in 10..30 {
            for x in 20..40 {
                mask.data[y * 64 + x] = true;
            }
        }
        let color = image::RgbImage::from_pixel(64, 48, image::Rgb([10, 120, 200]));
        let k = Intrinsics::new(600.0, 600.0, 32.0, 24.0, 64, 48);
        let pose = PoseCo::from_parts(
            nalgebra::UnitQuaternion::identity(),
            nalgebra::Vector3::new(0.0, 0.0, 0.45),
        );
        let part = Reference::from_frame(&color, &mask, pose, k);
        part.image.save(&p).unwrap();
        let r = Reference::from_segmented_image(&p).unwrap();
        assert_eq!(r.mask.count(), 400);
        let blank = dir.path().join("blank.png");
        image::RgbImage::from_pixel(10, 10, WHITE)
            .save(&blank)
            .unwrap();
        let e = Reference::from_segmented_image(&blank)
            .unwrap_err()
            .to_string();
        assert!(e.contains("blank.png") && e.contains("white"), "{e}");
    }
}
