//! `superpose cameras`: the V4L2 capture nodes of this machine, what each streams (formats,
//! sizes, rates), and which pairs look like one RGB-D camera — a node that streams depth
//! ([`DEPTH_FORMATS`]) and one that streams colour ([`COLOR_FORMATS`]) on the same bus (one
//! USB device: a RealSense's, an Orbbec's or a Kinect's nodes).

use std::path::{Path, PathBuf};

use super::{COLOR_FORMATS, DEPTH_FORMATS};

/// One format of a node and the sizes (with frame rates) it offers.
#[derive(Clone, Debug, PartialEq)]
pub struct Format {
    /// FourCC, trailing spaces trimmed.
    pub fourcc: String,
    /// The driver's description.
    pub description: String,
    /// Width, height and the frame rates offered at that size.
    pub sizes: Vec<(u32, u32, Vec<f64>)>,
}

/// One V4L2 node.
#[derive(Clone, Debug, PartialEq)]
pub struct Node {
    /// `/dev/videoN`.
    pub path: PathBuf,
    /// The driver (`uvcvideo`, `kinect`).
    pub driver: String,
    /// The device's name.
    pub card: String,
    /// Where it is plugged in (`usb-0000:00:14.0-1`): nodes of one camera share it.
    pub bus: String,
    /// What it streams.
    pub formats: Vec<Format>,
}

impl Node {
    fn streams(&self, formats: &[&str]) -> bool {
        self.formats
            .iter()
            .any(|f| formats.contains(&f.fourcc.as_str()))
    }
}

/// The `video*` nodes in `dev` (normally `/dev`), sorted by number; a node that cannot be
/// queried is given with why.
pub fn list(dev: &Path) -> Vec<Result<Node, (PathBuf, String)>> {
    let Ok(entries) = std::fs::read_dir(dev) else {
        return Vec::new();
    };
    let mut paths: Vec<(u32, PathBuf)> = entries
        .flatten()
        .filter_map(|e| {
            let name = e.file_name().to_string_lossy().to_string();
            let n = name.strip_prefix("video")?.parse::<u32>().ok()?;
            Some((n, e.path()))
        })
        .collect();
    paths.sort();
    paths
        .into_iter()
        .map(|(_, p)| query(&p).map_err(|e| (p, e.to_string())))
        .collect()
}

fn query(path: &Path) -> std::io::Result<Node> {
    use v4l::video::Capture;
    let dev = v4l::Device::with_path(path)?;
    let caps = dev.query_caps()?;
    let mut formats = Vec::new();
    for d in dev.enum_formats().unwrap_or_default() {
        let mut sizes = Vec::new();
        for s in dev.enum_framesizes(d.fourcc).unwrap_or_default() {
            for size in s.size.to_discrete() {
                let rates = dev
                    .enum_frameintervals(d.fourcc, size.width, size.height)
                    .unwrap_or_default()
                    .iter()
                    .filter_map(|i| match &i.interval {
                        v4l::frameinterval::FrameIntervalEnum::Discrete(f) if f.numerator > 0 => {
                            Some(f.denominator as f64 / f.numerator as f64)
                        }
                        _ => None,
                    })
                    .collect();
                sizes.push((size.width, size.height, rates));
            }
        }
        formats.push(Format {
            fourcc: String::from_utf8_lossy(&d.fourcc.repr)
                .trim_end()
                .to_string(),
            description: d.description,
            sizes,
        });
    }
    Ok(Node {
        path: path.to_path_buf(),
        driver: caps.driver,
        card: caps.card,
        bus: caps.bus,
        formats,
    })
}

/// The (colour, depth) node pairs that look like one RGB-D camera: on the same bus, one
/// streaming a colour format superpose reads, the other a depth format.
pub fn rgbd_pairs(nodes: &[Node]) -> Vec<(usize, usize)> {
    let mut pairs = Vec::new();
    for (d, depth) in nodes.iter().enumerate() {
        if !depth.streams(&DEPTH_FORMATS) {
            continue;
        }
        for (c, colour) in nodes.iter().enumerate() {
            if c != d
                && colour.bus == depth.bus
                && colour.streams(&COLOR_FORMATS)
                && !colour.streams(&DEPTH_FORMATS)
            {
                pairs.push((c, d));
            }
        }
    }
    pairs
}

/// The listing `superpose cameras` prints.
pub fn report(found: &[Result<Node, (PathBuf, String)>]) -> String {
    if found.is_empty() {
        return "no V4L2 devices\n".into();
    }
    let mut out = String::new();
    let nodes: Vec<Node> = found
        .iter()
        .filter_map(|n| n.as_ref().ok())
        .cloned()
        .collect();
    for n in found {
        match n {
            Err((p, e)) => out += &format!("{}: cannot be queried: {e}\n", p.display()),
            Ok(n) => {
                out += &format!(
                    "{}: {} ({}, {})\n",
                    n.path.display(),
                    n.card,
                    n.driver,
                    n.bus
                );
                for f in &n.formats {
                    let sizes: Vec<String> = f
                        .sizes
                        .iter()
                        .map(|(w, h, r)| {
                            let rates: Vec<String> = r.iter().map(|r| format!("{r:.0}")).collect();
                            format!("{w}×{h}@{}", rates.join("/"))
                        })
                        .collect();
                    out += &format!("  {} ({}): {}\n", f.fourcc, f.description, sizes.join(" "));
                }
            }
        }
    }
    let pairs = rgbd_pairs(&nodes);
    if pairs.is_empty() {
        out += "no pair looks like an RGB-D camera (a colour and a depth node on one bus)\n";
    }
    for (c, d) in pairs {
        out += &format!(
            "RGB-D camera: device = \"{}\", depth_device = \"{}\" ({})\n",
            nodes[c].path.display(),
            nodes[d].path.display(),
            nodes[c].card
        );
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn node(n: u32, bus: &str, fourccs: &[&str]) -> Node {
        Node {
            path: PathBuf::from(format!("/dev/video{n}")),
            driver: "uvcvideo".into(),
            card: "Intel(R) RealSense(TM) Depth Camera 435".into(),
            bus: bus.into(),
            formats: fourccs
                .iter()
                .map(|f| Format {
                    fourcc: f.to_string(),
                    description: String::new(),
                    sizes: vec![(640, 480, vec![30.0, 15.0])],
                })
                .collect(),
        }
    }

    /// A D435 (depth Z16, infrared GREY, colour YUYV on one USB port) and a webcam on
    /// another: the D435's depth and colour nodes are the pair; the webcam pairs with nothing.
    #[test]
    fn a_depth_and_a_colour_node_on_one_bus_are_a_camera() {
        let nodes = vec![
            node(0, "usb-1", &["Z16"]),
            node(1, "usb-1", &["GREY"]),
            node(2, "usb-1", &["YUYV", "MJPG"]),
            node(3, "usb-2", &["MJPG"]),
        ];
        assert_eq!(rgbd_pairs(&nodes), vec![(2, 0)]);
        let text = report(&nodes.into_iter().map(Ok).collect::<Vec<_>>());
        assert!(
            text.contains("device = \"/dev/video2\", depth_device = \"/dev/video0\""),
            "{text}"
        );
        assert!(text.contains("YUYV (): 640×480@30/15"), "{text}");
        assert_eq!(report(&[]), "no V4L2 devices\n");
    }
}
