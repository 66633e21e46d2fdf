//! A simulated depth camera with a ball detector: what a RealSense D435i and a detector
//! give the tracker.
//!
//! The detector is not simulated; the camera emits detections (pixel centre, depth,
//! confidence) with the errors a stereo depth camera has:
//!
//! - **Pinhole projection** of the ball's centre with the colour sensor's intrinsics
//!   ([`Intrinsics::d435i_color_848x480`]), plus Gaussian pixel noise on the detected
//!   centre ([`DepthCamera::pixel_sigma`], 1 px: a bounding-box centre on a ball 30-60 px
//!   across).
//! - **Depth** of the ball's front surface on the ray through its centre, with the stereo
//!   RMS error `sigma_z = z^2 s / (f B)` ([`StereoDepthNoise`]): Grunnet-Jepsen et al.,
//!   Intel, "Tuning depth cameras for best performance" (RealSense white paper), with the
//!   D435's 50 mm baseline, a subpixel accuracy of 0.08 and the depth imager's focal
//!   length at 848 x 480 (87 degrees horizontal field of view). That is 3.6 mm at 1 m and
//!   14 mm at 2 m.
//! - **60 Hz** exposures and a fixed **40 ms** latency from exposure to detection
//!   (frame transfer of the D435i plus a light detector); detections carry both times.
//! - **Missed detections**: at random (3 % of frames), when the ball is outside the
//!   image or behind the camera, and when an [`Occluder`] (the hand) lies on the ray.

use super::calibration::HandEye;
use crate::rng::Rng;
use nalgebra::{Point3, Vector3};

/// Pinhole intrinsics in pixels.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Intrinsics {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    pub width: u32,
    pub height: u32,
}

impl Intrinsics {
    /// The D435i colour sensor at 848 x 480 (datasheet field of view 69 x 42 degrees:
    /// `f = (size / 2) / tan(fov / 2)`).
    pub fn d435i_color_848x480() -> Intrinsics {
        let f = |pixels: f64, fov_deg: f64| 0.5 * pixels / (0.5 * fov_deg.to_radians()).tan();
        Intrinsics {
            fx: f(848.0, 69.0),
            fy: f(480.0, 42.0),
            cx: 424.0,
            cy: 240.0,
            width: 848,
            height: 480,
        }
    }

    /// The pixel of a camera-frame point in front of the camera (None behind it).
    pub fn project(&self, p: &Point3<f64>) -> Option<[f64; 2]> {
        (p.z > 1e-6).then(|| [self.fx * p.x / p.z + self.cx, self.fy * p.y / p.z + self.cy])
    }

    /// Whether a pixel lies on the image.
    pub fn contains(&self, pixel: [f64; 2]) -> bool {
        (0.0..self.width as f64).contains(&pixel[0])
            && (0.0..self.height as f64).contains(&pixel[1])
    }

    /// The ray through a pixel, scaled to z = 1.
    pub fn ray(&self, pixel: [f64; 2]) -> Vector3<f64> {
        Vector3::new(
            (pixel[0] - self.cx) / self.fx,
            (pixel[1] - self.cy) / self.fy,
            1.0,
        )
    }
}

/// Stereo depth error `sigma_z = z^2 subpixel / (focal baseline)` (see the module docs).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StereoDepthNoise {
    /// Depth imager focal length, px.
    pub focal_px: f64,
    /// Stereo baseline, m.
    pub baseline_m: f64,
    /// RMS subpixel disparity error, px.
    pub subpixel: f64,
}

impl StereoDepthNoise {
    /// The D435(i): 50 mm baseline, 848 px over 87 degrees, subpixel 0.08.
    pub fn d435i() -> StereoDepthNoise {
        StereoDepthNoise {
            focal_px: 424.0 / (0.5 * 87f64.to_radians()).tan(),
            baseline_m: 0.050,
            subpixel: 0.08,
        }
    }

    /// RMS depth error at depth `z` m, m.
    pub fn sigma(&self, z: f64) -> f64 {
        z * z * self.subpixel / (self.focal_px * self.baseline_m)
    }
}

/// Something that hides the ball when it lies on the camera's line of sight: a sphere
/// (the hand, taken as a ball around the palm).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Occluder {
    pub center: Point3<f64>,
    pub radius: f64,
}

impl Occluder {
    /// Whether the segment from `eye` to `target` passes through the sphere.
    pub fn blocks(&self, eye: &Point3<f64>, target: &Point3<f64>) -> bool {
        let d = target - eye;
        let length = d.norm();
        if length < 1e-12 {
            return false;
        }
        let u = d / length;
        let along = (self.center - eye).dot(&u).clamp(0.0, length);
        ((eye + u * along) - self.center).norm() < self.radius
    }
}

/// One detection of the ball.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Detection {
    /// Exposure time, s (the simulation clock).
    pub captured_at: f64,
    /// When the detection reaches the controller, s.
    pub available_at: f64,
    /// Detected centre, px.
    pub pixel: [f64; 2],
    /// Depth of the ball's front surface on the ray through the centre, m.
    pub depth: f64,
    /// Detector confidence in [0, 1].
    pub confidence: f64,
}

/// The camera: intrinsics, pose, rate, latency and noise.
#[derive(Clone, Debug, PartialEq)]
pub struct DepthCamera {
    pub intrinsics: Intrinsics,
    pub calibration: HandEye,
    /// Exposures per second.
    pub rate_hz: f64,
    /// Exposure to detection, s.
    pub latency_s: f64,
    /// RMS error of the detected centre, px.
    pub pixel_sigma: f64,
    pub depth_noise: StereoDepthNoise,
    /// Probability that a visible ball is not detected.
    pub miss_probability: f64,
}

impl DepthCamera {
    /// A D435i with a detector at `calibration` (the constants of the module docs).
    pub fn d435i(calibration: HandEye) -> DepthCamera {
        DepthCamera {
            intrinsics: Intrinsics::d435i_color_848x480(),
            calibration,
            rate_hz: 60.0,
            latency_s: 0.040,
            pixel_sigma: 1.0,
            depth_noise: StereoDepthNoise::d435i(),
            miss_probability: 0.03,
        }
    }

    /// Exposure times in `[start, end)`: every `1 / rate_hz` s from 0 on the clock.
    pub fn exposures(&self, start: f64, end: f64) -> impl Iterator<Item = f64> + '_ {
        let period = 1.0 / self.rate_hz;
        let first = (start / period).ceil() as i64;
        (first..)
            .map(move |k| k as f64 * period)
            .take_while(move |t| *t < end)
    }

    /// The noise-free measurement `(pixel, depth)` of a ball of `radius` centred at
    /// `center` (base frame), None where it is behind the camera.
    pub fn ideal(&self, center: &Point3<f64>, radius: f64) -> Option<([f64; 2], f64)> {
        let p = self.calibration.to_camera(center);
        let pixel = self.intrinsics.project(&p)?;
        let range = p.coords.norm();
        // The front surface on the ray through the centre: range - r along the ray.
        let depth = p.z * (1.0 - radius / range);
        (depth > 0.0).then_some((pixel, depth))
    }

    /// What the detector reports for the exposure at `t` of a ball of `radius` centred at
    /// `center` (base frame), with `occluders` in the scene; None when it is missed.
    pub fn observe(
        &self,
        t: f64,
        center: &Point3<f64>,
        radius: f64,
        occluders: &[Occluder],
        rng: &mut Rng,
    ) -> Option<Detection> {
        // Draw every random number each frame, so one change in visibility does not
        // shift the noise of every later frame.
        let (nu, nv, nd, miss) = (rng.normal(), rng.normal(), rng.normal(), rng.uniform());
        let (pixel, depth) = self.ideal(center, radius)?;
        if !self.intrinsics.contains(pixel) || miss < self.miss_probability {
            return None;
        }
        let eye = Point3::from(self.calibration.camera_to_base.translation.vector);
        if occluders.iter().any(|o| o.blocks(&eye, center)) {
            return None;
        }
        let pixel = [
            pixel[0] + self.pixel_sigma * nu,
            pixel[1] + self.pixel_sigma * nv,
        ];
        Some(Detection {
            captured_at: t,
            available_at: t + self.latency_s,
            pixel,
            depth: depth + self.depth_noise.sigma(depth) * nd,
            confidence: 0.9,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn camera() -> DepthCamera {
        let cal =
            HandEye::looking_at(Point3::new(1.6, 0.3, 0.9), Point3::new(0.7, 0.0, 0.5)).unwrap();
        DepthCamera::d435i(cal)
    }

    #[test]
    fn stereo_depth_error_is_the_white_paper_formula() {
        // 1 m: 1000^2 mm^2 * 0.08 / (446.8 px * 50 mm) = 3.58 mm; quadratic in distance.
        let noise = StereoDepthNoise::d435i();
        assert!(
            (noise.sigma(1.0) - 3.58e-3).abs() < 0.01e-3,
            "{}",
            noise.sigma(1.0)
        );
        assert!((noise.sigma(2.0) / noise.sigma(1.0) - 4.0).abs() < 1e-12);
    }

    #[test]
    fn the_target_projects_to_the_image_centre_and_the_depth_is_the_front_surface() {
        let cam = camera();
        let target = Point3::new(0.7, 0.0, 0.5);
        let (pixel, depth) = cam.ideal(&target, 0.03).unwrap();
        assert!((pixel[0] - 424.0).abs() < 1e-9 && (pixel[1] - 240.0).abs() < 1e-9);
        let range = (target - Point3::new(1.6, 0.3, 0.9)).norm();
        assert!((depth - (range - 0.03)).abs() < 1e-12);
        // Back through the ray: depth + r along the ray is the centre.
        let ray = cam.intrinsics.ray(pixel);
        let back = cam.calibration.to_base(&Point3::from(ray * (depth + 0.03)));
        assert!((back - target).norm() < 1e-9);
    }

    #[test]
    fn detections_carry_the_stated_noise_latency_and_misses() {
        let cam = camera();
        let center = Point3::new(0.75, 0.05, 0.6);
        let (ideal, depth) = cam.ideal(&center, 0.03).unwrap();
        let mut rng = Rng::new(5);
        let (mut du, mut dd, mut missed) = (vec![], vec![], 0);
        let n = 20_000;
        for k in 0..n {
            match cam.observe(k as f64 / 60.0, &center, 0.03, &[], &mut rng) {
                Some(d) => {
                    assert!((d.available_at - d.captured_at - 0.040).abs() < 1e-12);
                    du.push(d.pixel[0] - ideal[0]);
                    dd.push(d.depth - depth);
                }
                None => missed += 1,
            }
        }
        let rms = |v: &[f64]| (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt();
        assert!((rms(&du) - 1.0).abs() < 0.03, "pixel rms {}", rms(&du));
        let want = cam.depth_noise.sigma(depth);
        assert!(
            (rms(&dd) / want - 1.0).abs() < 0.03,
            "depth rms {} vs {want}",
            rms(&dd)
        );
        let miss_rate = missed as f64 / n as f64;
        assert!((miss_rate - 0.03).abs() < 0.005, "{miss_rate}");
        // A hand on the line of sight hides the ball; one beside it does not.
        let eye = Point3::from(cam.calibration.camera_to_base.translation.vector);
        let on_ray = Occluder {
            center: eye + (center - eye) * 0.8,
            radius: 0.05,
        };
        let beside = Occluder {
            center: on_ray.center + Vector3::new(0.0, 0.0, 0.2),
            radius: 0.05,
        };
        let seen = |o: Occluder, rng: &mut Rng| {
            (0..50)
                .filter(|k| cam.observe(*k as f64, &center, 0.03, &[o], rng).is_some())
                .count()
        };
        assert_eq!(seen(on_ray, &mut rng), 0);
        assert!(seen(beside, &mut rng) > 40);
        // Outside the image (far to the side) nothing is detected.
        let aside = Point3::new(0.7, 2.5, 0.5);
        assert!((0..20).all(|k| cam.observe(k as f64, &aside, 0.03, &[], &mut rng).is_none()));
    }

    #[test]
    fn exposures_are_on_the_camera_clock() {
        let cam = camera();
        let t: Vec<f64> = cam.exposures(0.01, 0.06).collect();
        assert_eq!(t.len(), 3);
        assert!((t[0] - 1.0 / 60.0).abs() < 1e-12 && (t[2] - 3.0 / 60.0).abs() < 1e-12);
    }
}
