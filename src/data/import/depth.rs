//! Aligned depth images and the camera intrinsics they come with.
//!
//! **Intrinsics** (`intrinsics.json`), the fields of librealsense's `rs2_intrinsics` and
//! the depth sensor's scale:
//!
//! ```json
//! {"width": 848, "height": 480, "fx": 616.9, "fy": 625.2, "ppx": 424.0, "ppy": 240.0,
//!  "depth_scale": 0.001, "model": "none", "coeffs": [0, 0, 0, 0, 0]}
//! ```
//!
//! `model` and `coeffs` are optional; a distortion model with a non-zero coefficient is
//! refused (undistort the images first: a pinhole is assumed everywhere).
//!
//! **Depth images**: one 16-bit greyscale PNG per colour frame, aligned to the colour
//! image (same size and intrinsics, as `rs2::align` to colour gives them), each pixel the
//! depth along the optical axis in units of `depth_scale` metres, 0 where the stereo match
//! failed. They live in `depth/`, named by the frame index (`000123.png` or `123.png`).
//!
//! **Sampling** ([`DepthImage::sample`]): the depth at a landmark is the median of the
//! valid pixels in a 5 x 5 window around it, after rejecting holes (0) and flying pixels
//! (more than 3 cm from the window's median: the mixed depths at a silhouette's edge). At
//! least 5 of the 25 pixels must survive, or the landmark has no depth in that frame.

use nalgebra::{Point3, Vector3};
use serde::Deserialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use crate::error::{Error, Result};
use crate::platform::camera::Intrinsics;

/// Half the side of the sampling window, px (5 x 5).
pub const WINDOW_HALF: i64 = 2;
/// Window pixels further than this from the window's median are flying pixels, m.
pub const FLYING_PIXEL_GAP: f64 = 0.03;
/// Valid pixels a window needs, of 25.
pub const MIN_VALID_PIXELS: usize = 5;

/// A camera's pinhole intrinsics and its depth unit.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CameraIntrinsics {
    /// The pinhole (focal lengths and principal point in px, image size).
    pub pinhole: Intrinsics,
    /// Metres per depth-image unit.
    pub depth_scale: f64,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct IntrinsicsFile {
    width: u32,
    height: u32,
    fx: f64,
    fy: f64,
    ppx: f64,
    ppy: f64,
    depth_scale: f64,
    #[serde(default)]
    model: Option<String>,
    #[serde(default)]
    coeffs: Option<Vec<f64>>,
}

impl CameraIntrinsics {
    /// Reads `intrinsics.json`; errors name the file and the field.
    pub fn read(path: &Path) -> Result<CameraIntrinsics> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        CameraIntrinsics::parse(&text, path)
    }

    /// Parses the text of an intrinsics file (`path` names it in errors).
    pub fn parse(text: &str, path: &Path) -> Result<CameraIntrinsics> {
        let f: IntrinsicsFile = serde_json::from_str(text)
            .map_err(|e| Error::format(path, format!("not a camera intrinsics file: {e}")))?;
        let positive = [("fx", f.fx), ("fy", f.fy), ("depth_scale", f.depth_scale)];
        for (name, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(Error::format(
                    path,
                    format!("{name} is {v}; it must be a positive number"),
                ));
            }
        }
        if f.width == 0 || f.height == 0 {
            return Err(Error::format(
                path,
                format!("image size {} x {} is empty", f.width, f.height),
            ));
        }
        for (name, v) in [("ppx", f.ppx), ("ppy", f.ppy)] {
            if !v.is_finite() {
                return Err(Error::format(path, format!("{name} is {v}")));
            }
        }
        if let Some(c) = &f.coeffs {
            if c.iter().any(|v| v.abs() > 1e-6) {
                return Err(Error::format(
                    path,
                    format!(
                        "distortion model {:?} with coefficients {c:?}: only undistorted (pinhole) images are supported",
                        f.model.as_deref().unwrap_or("unnamed")
                    ),
                ));
            }
        }
        Ok(CameraIntrinsics {
            pinhole: Intrinsics {
                fx: f.fx,
                fy: f.fy,
                cx: f.ppx,
                cy: f.ppy,
                width: f.width,
                height: f.height,
            },
            depth_scale: f.depth_scale,
        })
    }

    /// The JSON text of these intrinsics (as [`CameraIntrinsics::parse`] reads it).
    pub fn to_json(&self) -> String {
        let p = &self.pinhole;
        format!(
            "{{\"width\": {}, \"height\": {}, \"fx\": {}, \"fy\": {}, \"ppx\": {}, \"ppy\": {}, \"depth_scale\": {}, \"model\": \"none\", \"coeffs\": [0, 0, 0, 0, 0]}}\n",
            p.width, p.height, p.fx, p.fy, p.cx, p.cy, self.depth_scale
        )
    }

    /// The camera-frame point at pixel `(u, v)` and depth `z` (m along the optical axis).
    pub fn deproject(&self, pixel: [f64; 2], z: f64) -> Point3<f64> {
        Point3::from(self.pinhole.ray(pixel) * z)
    }

    /// The pixel and depth of a camera-frame point in front of the camera.
    pub fn project(&self, p: &Point3<f64>) -> Option<([f64; 2], f64)> {
        self.pinhole.project(p).map(|px| (px, p.z))
    }

    /// The optical ray through `pixel`, unit length.
    pub fn unit_ray(&self, pixel: [f64; 2]) -> Vector3<f64> {
        self.pinhole.ray(pixel).normalize()
    }
}

/// One aligned depth image, in metres.
#[derive(Clone, Debug, PartialEq)]
pub struct DepthImage {
    pub width: u32,
    pub height: u32,
    /// Row-major raw values (0 = no depth).
    pub raw: Vec<u16>,
    /// Metres per raw unit.
    pub scale: f64,
}

impl DepthImage {
    /// Reads a 16-bit greyscale PNG and checks its size against `intrinsics`.
    pub fn read(path: &Path, intrinsics: &CameraIntrinsics) -> Result<DepthImage> {
        let file = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
        let decoder = png::Decoder::new(std::io::BufReader::new(file));
        let mut reader = decoder
            .read_info()
            .map_err(|e| Error::format(path, format!("not a PNG: {e}")))?;
        let info = reader.info();
        let (width, height) = (info.width, info.height);
        if info.bit_depth != png::BitDepth::Sixteen || info.color_type != png::ColorType::Grayscale
        {
            return Err(Error::format(
                path,
                format!(
                    "depth image is {:?} {:?}; expected 16-bit greyscale",
                    info.bit_depth, info.color_type
                ),
            ));
        }
        let p = &intrinsics.pinhole;
        if (width, height) != (p.width, p.height) {
            return Err(Error::format(
                path,
                format!(
                    "depth image is {width} x {height} but the intrinsics say {} x {}: the depth must be aligned to the colour image",
                    p.width, p.height
                ),
            ));
        }
        let mut bytes = vec![0; reader.output_buffer_size()];
        reader
            .next_frame(&mut bytes)
            .map_err(|e| Error::format(path, format!("unreadable PNG data: {e}")))?;
        // PNG stores 16-bit samples big-endian.
        let raw = bytes
            .chunks_exact(2)
            .take((width * height) as usize)
            .map(|b| u16::from_be_bytes([b[0], b[1]]))
            .collect();
        Ok(DepthImage {
            width,
            height,
            raw,
            scale: intrinsics.depth_scale,
        })
    }

    /// Writes the image as a 16-bit greyscale PNG, atomically.
    pub fn write(&self, path: &Path) -> Result<()> {
        let mut bytes = Vec::new();
        {
            let mut encoder = png::Encoder::new(&mut bytes, self.width, self.height);
            encoder.set_color(png::ColorType::Grayscale);
            encoder.set_depth(png::BitDepth::Sixteen);
            let mut writer = encoder
                .write_header()
                .map_err(|e| Error::format(path, format!("PNG header: {e}")))?;
            let data: Vec<u8> = self.raw.iter().flat_map(|v| v.to_be_bytes()).collect();
            writer
                .write_image_data(&data)
                .map_err(|e| Error::format(path, format!("PNG data: {e}")))?;
        }
        crate::fsutil::write_atomic(path, &bytes)
    }

    /// The robust depth at `pixel` (module docs), m; None where the window has too few
    /// valid pixels or lies off the image.
    pub fn sample(&self, pixel: [f64; 2]) -> Option<f64> {
        if !(pixel[0].is_finite() && pixel[1].is_finite()) {
            return None;
        }
        let (cu, cv) = (pixel[0].floor() as i64, pixel[1].floor() as i64);
        let mut values = Vec::with_capacity(25);
        for v in cv - WINDOW_HALF..=cv + WINDOW_HALF {
            for u in cu - WINDOW_HALF..=cu + WINDOW_HALF {
                if u < 0 || v < 0 || u >= self.width as i64 || v >= self.height as i64 {
                    continue;
                }
                let raw = self.raw[(v * self.width as i64 + u) as usize];
                if raw > 0 {
                    values.push(raw as f64 * self.scale);
                }
            }
        }
        if values.len() < MIN_VALID_PIXELS {
            return None;
        }
        let first = median(&mut values);
        let mut kept: Vec<f64> = values
            .into_iter()
            .filter(|d| (d - first).abs() <= FLYING_PIXEL_GAP)
            .collect();
        (kept.len() >= MIN_VALID_PIXELS).then(|| median(&mut kept))
    }
}

/// The median of a non-empty slice (the lower middle for an even count: a value that was
/// measured, not an average across a depth edge).
fn median(values: &mut [f64]) -> f64 {
    values.sort_by(f64::total_cmp);
    values[(values.len() - 1) / 2]
}

/// The depth images of a recording, by frame index.
#[derive(Clone, Debug, Default)]
pub struct DepthFolder {
    files: BTreeMap<u64, PathBuf>,
}

impl DepthFolder {
    /// Lists `folder`'s `<frame>.png` files; another file name is an error naming it.
    pub fn list(folder: &Path) -> Result<DepthFolder> {
        let entries = std::fs::read_dir(folder).map_err(|e| Error::io(folder, e))?;
        let mut files = BTreeMap::new();
        for entry in entries {
            let path = entry.map_err(|e| Error::io(folder, e))?.path();
            let stem = path.file_stem().and_then(|s| s.to_str()).unwrap_or("");
            let is_png = path.extension().and_then(|e| e.to_str()) == Some("png");
            match (is_png, stem.parse::<u64>()) {
                (true, Ok(frame)) => {
                    if let Some(other) = files.insert(frame, path.clone()) {
                        return Err(Error::format(
                            &path,
                            format!(
                                "frame {frame} has a second depth image, {}",
                                other.display()
                            ),
                        ));
                    }
                }
                _ => {
                    return Err(Error::format(
                        &path,
                        "a depth image must be named <frame index>.png (e.g. 000123.png)",
                    ))
                }
            }
        }
        Ok(DepthFolder { files })
    }

    /// The image of `frame`, if the folder has one.
    pub fn path(&self, frame: u64) -> Option<&Path> {
        self.files.get(&frame).map(PathBuf::as_path)
    }

    /// Number of images.
    pub fn len(&self) -> usize {
        self.files.len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.files.is_empty()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn intrinsics() -> CameraIntrinsics {
        CameraIntrinsics::parse(
            r#"{"width": 64, "height": 48, "fx": 50, "fy": 52, "ppx": 31.5, "ppy": 23.5, "depth_scale": 0.001}"#,
            Path::new("intrinsics.json"),
        )
        .unwrap()
    }

    fn image(fill: impl Fn(i64, i64) -> u16) -> DepthImage {
        let raw = (0..48)
            .flat_map(|v| (0..64).map(move |u| (u, v)))
            .map(|(u, v)| fill(u, v))
            .collect();
        DepthImage {
            width: 64,
            height: 48,
            raw,
            scale: 0.001,
        }
    }

    #[test]
    fn deprojection_inverts_projection() {
        let k = intrinsics();
        let p = Point3::new(0.12, -0.05, 1.3);
        let (px, z) = k.project(&p).unwrap();
        assert!((k.deproject(px, z) - p).norm() < 1e-12);
    }

    #[test]
    fn the_sample_ignores_holes_and_flying_pixels() {
        // 1.5 m everywhere, with holes on one column and a background pixel (4 m) and a
        // mixed edge pixel (1.7 m) inside the window.
        let img = image(|u, v| match (u, v) {
            (10, _) => 0,
            (11, 20) => 4000,
            (12, 21) => 1700,
            _ => 1500,
        });
        assert_eq!(img.sample([11.5, 20.5]), Some(1.5));
        // A window that is all holes but four pixels has no depth.
        let sparse = image(|u, v| if u == 11 && v < 24 && v > 19 { 1500 } else { 0 });
        assert_eq!(sparse.sample([11.5, 21.5]), None);
        assert_eq!(img.sample([f64::NAN, 2.0]), None);
    }

    #[test]
    fn a_png_round_trips_and_a_wrong_size_is_named() {
        let dir = std::env::temp_dir().join(format!("xembody-depth-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("000007.png");
        let img = image(|u, v| (1000 + u * 10 + v) as u16);
        img.write(&path).unwrap();
        assert_eq!(DepthImage::read(&path, &intrinsics()).unwrap(), img);
        let mut other = intrinsics();
        other.pinhole.width = 640;
        let err = DepthImage::read(&path, &other).unwrap_err().to_string();
        assert!(
            err.contains("000007.png") && err.contains("64 x 48"),
            "{err}"
        );
        let folder = DepthFolder::list(&dir).unwrap();
        assert_eq!(folder.path(7), Some(path.as_path()));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn bad_intrinsics_name_the_field() {
        let zero_scale = r#"{"width": 64, "height": 48, "fx": 50, "fy": 52, "ppx": 31.5, "ppy": 23.5, "depth_scale": 0}"#;
        let err = CameraIntrinsics::parse(zero_scale, Path::new("cam/intrinsics.json"))
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("cam/intrinsics.json") && err.contains("depth_scale"),
            "{err}"
        );
        let distorted = r#"{"width": 64, "height": 48, "fx": 50, "fy": 52, "ppx": 31.5, "ppy": 23.5, "depth_scale": 0.001, "model": "brown_conrady", "coeffs": [0.1, 0, 0, 0, 0]}"#;
        let err = CameraIntrinsics::parse(distorted, Path::new("i.json"))
            .unwrap_err()
            .to_string();
        assert!(err.contains("brown_conrady"), "{err}");
    }
}
