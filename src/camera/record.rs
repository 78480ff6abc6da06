//! `superpose record`: what the camera sees written as a BOP scene (rgb, depth at 0.1 mm,
//! `scene_camera.json` with each frame's intrinsics, no ground truth), so a site's sequence
//! can be replayed through the daemon (`source = "bop"`) and evaluated. Bounded by a frame
//! count and a size; the scene written so far stays a valid scene whatever stops it.

use std::path::{Path, PathBuf};

use super::{CameraError, RgbdSource};
use crate::bop::{BopError, SceneWriter};

/// How a recording ended.
#[derive(Clone, Debug, PartialEq)]
pub struct Recorded {
    /// The scene folder.
    pub dir: PathBuf,
    /// Frames written.
    pub frames: u32,
    /// Bytes of images written.
    pub bytes: u64,
    /// Frames the camera delivered corrupt (skipped).
    pub bad: u32,
    /// Why it stopped before the frame count (`None`: all frames written).
    pub stopped: Option<String>,
}

/// Consecutive timeouts after which the camera counts as gone.
const MAX_TIMEOUTS: u32 = 50;

/// Records up to `frames` frames of `source` into scene 1 of `dataset`, stopping before the
/// images would pass `max_bytes` (judged by the last frame's size: the first is always
/// written).
pub fn record(
    source: &mut dyn RgbdSource,
    frames: u32,
    dataset: &Path,
    max_bytes: u64,
) -> Result<Recorded, BopError> {
    let mut writer = SceneWriter::create(dataset, "test", 1, 0.1)?;
    let dir = writer.dir().to_path_buf();
    let (mut written, mut bytes, mut bad, mut timeouts) = (0u32, 0u64, 0u32, 0u32);
    let mut last_size = 0u64;
    let mut stopped = None;
    while written < frames {
        if bytes + last_size > max_bytes {
            stopped = Some(format!(
                "stopped at the size limit ({max_bytes} bytes) after {written} frames"
            ));
            break;
        }
        let frame = match source.next_frame() {
            Ok(f) => f,
            Err(CameraError::Timeout { .. }) if timeouts < MAX_TIMEOUTS => {
                timeouts += 1;
                continue;
            }
            Err(CameraError::BadFrame { .. }) => {
                bad += 1;
                continue;
            }
            Err(e) => {
                stopped = Some(format!("the camera stopped after {written} frames: {e}"));
                break;
            }
        };
        timeouts = 0;
        let result = writer.write_frame(written, &frame, &[]);
        if let Err(e) = result {
            stopped = Some(format!("cannot write frame {written}: {e}"));
            break;
        }
        let name = format!("{written:06}.png");
        last_size = ["rgb", "depth"]
            .iter()
            .filter_map(|sub| std::fs::metadata(dir.join(sub).join(&name)).ok())
            .map(|m| m.len())
            .sum();
        bytes += last_size;
        written += 1;
    }
    writer.finish()?;
    Ok(Recorded {
        dir,
        frames: written,
        bytes,
        bad,
        stopped,
    })
}
