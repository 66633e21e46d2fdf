//! An extended Kalman filter that tracks a ball in flight from camera detections, and
//! predicts where and when it comes down through a height.
//!
//! - **State**: position and velocity of the ball's centre in panda_link0, `x = (p, v)`.
//! - **Process**: free flight under gravity with linear air damping
//!   ([`Ballistic`], exact and linear), plus white acceleration noise of spectral density
//!   [`TrackerConfig::acceleration_psd`] for what the model leaves out (spin, the drag's
//!   true quadratic law).
//! - **Measurement**: a [`Detection`]'s pixel and depth, `h(x)` = the camera's projection
//!   of the centre through the hand-eye calibration and the depth of the front surface,
//!   with the camera's pixel and stereo-depth errors as its covariance. `h` is not linear,
//!   hence the extended filter: it is linearised at each prediction.
//! - **Gating**: a detection whose innovation has squared Mahalanobis distance above
//!   [`TrackerConfig::gate_chi2`] (3 degrees of freedom) is rejected and counted. After
//!   [`TrackerConfig::reinit_after`] rejections in a row the filter restarts from the
//!   latest detection (the ball was not in free flight: still in the hand, or bounced).
//! - **Missed frames** need nothing: the next detection is predicted over the longer gap,
//!   with the covariance grown accordingly.
//!
//! Detections must arrive in exposure order (a camera's do; latency is constant).

use super::ballistic::Ballistic;
use super::camera::{DepthCamera, Detection};
use crate::error::{Error, Result};
use crate::task::Ball;
use nalgebra::{Matrix3, Matrix6, Point3, SMatrix, Vector3, Vector6};

/// 3 x 6 measurement Jacobian.
type Jacobian = SMatrix<f64, 3, 6>;

/// Settings of [`BallTracker`].
#[derive(Clone, Debug, PartialEq)]
pub struct TrackerConfig {
    /// The camera model the detections come from (intrinsics, calibration, noise).
    pub camera: DepthCamera,
    /// Radius of the tracked ball, m (the depth is of its front surface).
    pub ball_radius: f64,
    /// The flight model.
    pub flight: Ballistic,
    /// Spectral density of the unmodelled acceleration, m^2/s^3.
    pub acceleration_psd: f64,
    /// Standard deviation of the velocity when a track starts, m/s.
    pub initial_velocity_sigma: f64,
    /// Gate on the squared Mahalanobis distance of an innovation (3 dof).
    pub gate_chi2: f64,
    /// Rejections in a row after which the track restarts.
    pub reinit_after: usize,
    /// Accepted updates after which a track counts as confirmed free flight.
    pub confirm_after: usize,
}

impl TrackerConfig {
    /// A tracker for `ball` seen by `camera`. The constants: 0.05 m^2/s^3 of unmodelled
    /// acceleration (0.2 m/s^2 RMS over 1 s: the simulated drag is linear and known);
    /// 3 m/s initial velocity spread (faster than any toss here); the 99.9 % chi-square
    /// gate for 3 dof (16.27); restart after 3 rejections; confirmed after 4 updates.
    pub fn new(camera: DepthCamera, ball: Ball) -> TrackerConfig {
        TrackerConfig {
            camera,
            ball_radius: ball.radius(),
            flight: Ballistic::for_ball(ball),
            acceleration_psd: 0.05,
            initial_velocity_sigma: 3.0,
            gate_chi2: 16.27,
            reinit_after: 3,
            confirm_after: 4,
        }
    }
}

/// The filter's estimate at a time.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BallEstimate {
    /// Time of the estimate, s.
    pub time: f64,
    pub position: Point3<f64>,
    pub velocity: Vector3<f64>,
    /// Covariance of `(p, v)`.
    pub covariance: Matrix6<f64>,
}

/// Where and when the ball is predicted to come down through a height.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Intercept {
    /// Predicted time, s (the simulation clock).
    pub time: f64,
    /// Its standard deviation, s.
    pub time_sigma: f64,
    /// Predicted centre of the ball at that time.
    pub position: Point3<f64>,
    /// Covariance of `position`, m^2 (first order).
    pub position_covariance: Matrix3<f64>,
    /// Predicted velocity at that time.
    pub velocity: Vector3<f64>,
}

impl Intercept {
    /// RMS horizontal position uncertainty, m.
    pub fn horizontal_sigma(&self) -> f64 {
        (self.position_covariance[(0, 0)] + self.position_covariance[(1, 1)]).sqrt()
    }
}

/// What one detection did to the track.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum UpdateOutcome {
    /// A track started from this detection.
    Started,
    /// The detection was fused.
    Accepted,
    /// The detection failed the gate and was ignored.
    Rejected,
    /// Too many rejections in a row: the track restarted from this detection.
    Restarted,
}

/// The EKF of the module docs.
#[derive(Clone, Debug)]
pub struct BallTracker {
    config: TrackerConfig,
    estimate: Option<BallEstimate>,
    accepted: usize,
    rejected_in_a_row: usize,
    /// Detections rejected by the gate since the tracker was made.
    pub rejected_total: usize,
}

impl BallTracker {
    pub fn new(config: TrackerConfig) -> BallTracker {
        BallTracker {
            config,
            estimate: None,
            accepted: 0,
            rejected_in_a_row: 0,
            rejected_total: 0,
        }
    }

    pub fn config(&self) -> &TrackerConfig {
        &self.config
    }

    /// Whether the track has enough accepted detections to be taken as free flight.
    pub fn confirmed(&self) -> bool {
        self.estimate.is_some() && self.accepted >= self.config.confirm_after
    }

    /// The estimate at the last fused detection's exposure.
    pub fn estimate(&self) -> Option<&BallEstimate> {
        self.estimate.as_ref()
    }

    /// Fuses one detection (exposure order; an earlier one than the track is an error).
    pub fn update(&mut self, detection: &Detection) -> Result<UpdateOutcome> {
        if !detection.depth.is_finite() || detection.depth <= 0.0 {
            return Err(Error::invalid(
                "ball tracker",
                format!(
                    "detection at {:.4} s has depth {}",
                    detection.captured_at, detection.depth
                ),
            ));
        }
        let Some(prior) = self.predict(detection.captured_at)? else {
            self.start(detection);
            return Ok(UpdateOutcome::Started);
        };
        let (expected, h) = self.measure(&prior.position)?;
        let sigma_px = self.config.camera.pixel_sigma;
        let sigma_d = self.config.camera.depth_noise.sigma(expected.z);
        let r = Matrix3::from_diagonal(&Vector3::new(
            sigma_px * sigma_px,
            sigma_px * sigma_px,
            sigma_d * sigma_d,
        ));
        let z = Vector3::new(detection.pixel[0], detection.pixel[1], detection.depth);
        let innovation = z - expected;
        let s = h * prior.covariance * h.transpose() + r;
        let s_inv = s
            .try_inverse()
            .ok_or_else(|| Error::NonFinite("ball tracker: innovation covariance".into()))?;
        let distance = (innovation.transpose() * s_inv * innovation)[0];
        // A NaN distance fails the gate too.
        if distance.is_nan() || distance > self.config.gate_chi2 {
            self.rejected_total += 1;
            self.rejected_in_a_row += 1;
            if self.rejected_in_a_row >= self.config.reinit_after {
                self.start(detection);
                return Ok(UpdateOutcome::Restarted);
            }
            return Ok(UpdateOutcome::Rejected);
        }
        let gain = prior.covariance * h.transpose() * s_inv;
        let x = state(&prior) + gain * innovation;
        // Joseph form: stays symmetric and positive under rounding.
        let i_kh = Matrix6::identity() - gain * h;
        let p = i_kh * prior.covariance * i_kh.transpose() + gain * r * gain.transpose();
        if !x.iter().all(|v| v.is_finite()) {
            return Err(Error::NonFinite("ball tracker: state after update".into()));
        }
        self.estimate = Some(from_state(
            detection.captured_at,
            &x,
            0.5 * (p + p.transpose()),
        ));
        self.accepted += 1;
        self.rejected_in_a_row = 0;
        Ok(UpdateOutcome::Accepted)
    }

    /// The estimate carried forward to `time` (None before a track exists); `time` before
    /// the last fused detection is an error.
    pub fn predict(&self, time: f64) -> Result<Option<BallEstimate>> {
        let Some(e) = &self.estimate else {
            return Ok(None);
        };
        let dt = time - e.time;
        if dt < -1e-9 {
            return Err(Error::invalid(
                "ball tracker",
                format!(
                    "detection at {time:.4} s is older than the track ({:.4} s); detections must come in exposure order",
                    e.time
                ),
            ));
        }
        let dt = dt.max(0.0);
        let (f, b) = self.config.flight.transition(dt);
        let x = f * state(e) + b;
        let p = f * e.covariance * f.transpose() + self.process_noise(dt);
        Ok(Some(from_state(time, &x, p)))
    }

    /// The first descending crossing of height `z` after the last fused detection, with
    /// its first-order uncertainty (None without a track, or if the ball does not come
    /// down through `z`).
    pub fn intercept_height(&self, z: f64) -> Option<Intercept> {
        let e = self.estimate.as_ref()?;
        let flight = &self.config.flight;
        let dt = flight.time_to_height(e.position, e.velocity, z)?;
        let (f, b) = flight.transition(dt);
        let x = f * state(e) + b;
        let velocity = Vector3::new(x[3], x[4], x[5]);
        // The crossing time moves with the state: dz(t*) = 0 gives
        // dt*/dx = -F_z / vz(t*); the position at t* moves by F_p + v(t*) dt*/dx.
        let row_z = f.fixed_view::<1, 6>(2, 0).into_owned();
        let dt_dx = row_z / -velocity.z;
        let jacobian = f.fixed_view::<3, 6>(0, 0).into_owned() + velocity * dt_dx;
        let noise = self.process_noise(dt);
        let cov = jacobian * (e.covariance + noise) * jacobian.transpose();
        let time_var = (dt_dx * (e.covariance + noise) * dt_dx.transpose())[0];
        Some(Intercept {
            time: e.time + dt,
            time_sigma: time_var.max(0.0).sqrt(),
            position: Point3::new(x[0], x[1], x[2]),
            position_covariance: cov,
            velocity,
        })
    }

    /// Starts a track at a detection: the centre from the back-projected pixel and depth,
    /// velocity zero with [`TrackerConfig::initial_velocity_sigma`].
    fn start(&mut self, d: &Detection) {
        let cam = &self.config.camera;
        let ray = cam.intrinsics.ray(d.pixel);
        let scale = ray.norm();
        // The surface point is at depth z along the ray (z = 1 scaling), range z |ray|;
        // the centre is one radius further along it.
        let range = d.depth * scale + self.config.ball_radius;
        let center = cam.calibration.to_base(&Point3::from(ray / scale * range));
        // Position spread: the measurement's, mapped through the ray (pixel error grows
        // with range, depth error along the ray).
        let sigma_lateral = range * cam.pixel_sigma / cam.intrinsics.fx;
        let sigma_depth = cam.depth_noise.sigma(d.depth);
        let sigma_p = sigma_lateral.max(sigma_depth);
        let sigma_v = self.config.initial_velocity_sigma;
        let mut p = Matrix6::zeros();
        for i in 0..3 {
            p[(i, i)] = sigma_p * sigma_p;
            p[(i + 3, i + 3)] = sigma_v * sigma_v;
        }
        self.estimate = Some(BallEstimate {
            time: d.captured_at,
            position: center,
            velocity: Vector3::zeros(),
            covariance: p,
        });
        self.accepted = 1;
        self.rejected_in_a_row = 0;
    }

    /// The expected measurement at a base-frame centre and its Jacobian in the state.
    fn measure(&self, center: &Point3<f64>) -> Result<(Vector3<f64>, Jacobian)> {
        let cam = &self.config.camera;
        let k = &cam.intrinsics;
        let rotation_t = cam
            .calibration
            .camera_to_base
            .rotation
            .inverse()
            .to_rotation_matrix();
        let p = cam.calibration.to_camera(center);
        if p.z <= self.config.ball_radius {
            return Err(Error::invalid(
                "ball tracker",
                format!("the track's ball is behind the camera (z = {:.3} m)", p.z),
            ));
        }
        let range = p.coords.norm();
        let r = self.config.ball_radius;
        let expected = Vector3::new(
            k.fx * p.x / p.z + k.cx,
            k.fy * p.y / p.z + k.cy,
            p.z * (1.0 - r / range),
        );
        // d(measurement)/d(p_camera), then through p_camera = R^T (p - t).
        let mut dm = Matrix3::zeros();
        dm[(0, 0)] = k.fx / p.z;
        dm[(0, 2)] = -k.fx * p.x / (p.z * p.z);
        dm[(1, 1)] = k.fy / p.z;
        dm[(1, 2)] = -k.fy * p.y / (p.z * p.z);
        // depth = z - r z / range: d/dp = e_z - r (e_z / range - z p / range^3).
        let grad =
            Vector3::new(0.0, 0.0, 1.0) * (1.0 - r / range) + p.coords * (r * p.z / range.powi(3));
        dm.set_row(2, &grad.transpose());
        let mut h = Jacobian::zeros();
        h.fixed_view_mut::<3, 3>(0, 0)
            .copy_from(&(dm * rotation_t.matrix()));
        Ok((expected, h))
    }

    /// Discrete white-noise-acceleration covariance over `dt` per axis:
    /// `q [[dt^3/3, dt^2/2], [dt^2/2, dt]]`.
    fn process_noise(&self, dt: f64) -> Matrix6<f64> {
        let q = self.config.acceleration_psd;
        let mut out = Matrix6::zeros();
        for i in 0..3 {
            out[(i, i)] = q * dt.powi(3) / 3.0;
            out[(i, i + 3)] = q * dt * dt / 2.0;
            out[(i + 3, i)] = q * dt * dt / 2.0;
            out[(i + 3, i + 3)] = q * dt;
        }
        out
    }
}

fn state(e: &BallEstimate) -> Vector6<f64> {
    Vector6::new(
        e.position.x,
        e.position.y,
        e.position.z,
        e.velocity.x,
        e.velocity.y,
        e.velocity.z,
    )
}

fn from_state(time: f64, x: &Vector6<f64>, covariance: Matrix6<f64>) -> BallEstimate {
    BallEstimate {
        time,
        position: Point3::new(x[0], x[1], x[2]),
        velocity: Vector3::new(x[3], x[4], x[5]),
        covariance,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::platform::calibration::HandEye;
    use crate::rng::Rng;

    /// The camera of the platform tests: 1.1 m from the toss, in front and above, looking
    /// down at 60 degrees (the ball in flight is above the hand, so the hand does not hide
    /// it, and the stereo depth error lies mostly along the vertical).
    fn camera() -> DepthCamera {
        let cal =
            HandEye::looking_at(Point3::new(1.2, 0.2, 1.45), Point3::new(0.7, 0.0, 0.5)).unwrap();
        DepthCamera::d435i(cal)
    }

    /// One toss like the expert's: released near (0.70, 0, 0.47) at 1.1-1.4 m/s upward,
    /// caught 8-15 cm below the release. Returns the release state, the catch height and
    /// the true crossing (time after release, position).
    struct Toss {
        p0: Point3<f64>,
        v0: Vector3<f64>,
        catch_z: f64,
        catch_t: f64,
        catch_p: Point3<f64>,
    }

    fn toss(ball: Ball, rng: &mut Rng) -> Toss {
        let flight = Ballistic::for_ball(ball);
        let p0 = Point3::new(0.70 + rng.range(-0.03, 0.03), rng.range(-0.03, 0.03), 0.47);
        let v0 = Vector3::new(
            rng.range(-0.15, 0.15),
            rng.range(-0.1, 0.1),
            rng.range(1.1, 1.4),
        );
        let catch_z = p0.z - rng.range(0.08, 0.15);
        let catch_t = flight.time_to_height(p0, v0, catch_z).unwrap();
        let catch_p = flight.propagate(p0, v0, catch_t).0;
        Toss {
            p0,
            v0,
            catch_z,
            catch_t,
            catch_p,
        }
    }

    /// Every detection of the flight (exposures from the release to the catch).
    fn detections(cam: &DepthCamera, ball: Ball, t: &Toss, rng: &mut Rng) -> Vec<Detection> {
        let flight = Ballistic::for_ball(ball);
        cam.exposures(0.0, t.catch_t)
            .filter_map(|time| {
                let center = flight.propagate(t.p0, t.v0, time).0;
                cam.observe(time, &center, ball.radius(), &[], rng)
            })
            .collect()
    }

    /// The tracker after every detection available by `time`.
    fn tracked(cam: &DepthCamera, ball: Ball, detections: &[Detection], time: f64) -> BallTracker {
        let mut tracker = BallTracker::new(TrackerConfig::new(cam.clone(), ball));
        for d in detections.iter().filter(|d| d.available_at <= time) {
            tracker.update(d).unwrap();
        }
        tracker
    }

    #[test]
    fn measurement_jacobian_matches_finite_differences() {
        let tracker = BallTracker::new(TrackerConfig::new(camera(), Ball::Tennis));
        let p = Point3::new(0.66, 0.07, 0.58);
        let (m, h) = tracker.measure(&p).unwrap();
        for axis in 0..3 {
            let step = 1e-6;
            let mut q = p;
            q[axis] += step;
            let (mq, _) = tracker.measure(&q).unwrap();
            let fd = (mq - m) / step;
            for row in 0..3 {
                let want = fd[row];
                assert!(
                    (h[(row, axis)] - want).abs() < 1e-4 * want.abs().max(1e-3),
                    "d m{row} / d p{axis}: {} vs {want}",
                    h[(row, axis)]
                );
            }
            // Velocity does not enter the measurement.
            assert!(h.fixed_view::<3, 3>(0, 3).iter().all(|v| *v == 0.0));
        }
    }

    #[test]
    fn the_intercept_is_known_within_a_centimetre_150_ms_before_the_catch() {
        // RMS over 200 tosses per ball of the predicted crossing of the catch height
        // against the true one, from the detections available 300, 150 and 50 ms before
        // the catch. At 300 ms the ball has been in the air about 20 ms, less than the
        // camera's latency: no detection has arrived yet, and that is reported.
        let cam = camera();
        for ball in Ball::ALL {
            for (lead, bound) in [(0.300, None), (0.150, Some(0.010)), (0.050, Some(0.007))] {
                let mut rng = Rng::new(11);
                let (mut sq, mut time_sq, mut n, mut tosses) = (0.0, 0.0, 0, 0);
                for _ in 0..200 {
                    let t = toss(ball, &mut rng);
                    let dets = detections(&cam, ball, &t, &mut rng);
                    let tracker = tracked(&cam, ball, &dets, t.catch_t - lead);
                    tosses += 1;
                    if !tracker.confirmed() {
                        continue;
                    }
                    let i = tracker.intercept_height(t.catch_z).unwrap();
                    sq += (i.position - t.catch_p).norm_squared();
                    time_sq += (i.time - t.catch_t).powi(2);
                    n += 1;
                }
                let rms = (sq / n.max(1) as f64).sqrt();
                let time_rms = (time_sq / n.max(1) as f64).sqrt();
                println!(
                    "{ball:?}, {:.0} ms before the catch: {n}/{tosses} tracks confirmed, intercept RMS {:.1} mm, time RMS {:.1} ms",
                    1e3 * lead,
                    1e3 * rms,
                    1e3 * time_rms
                );
                if let Some(bound) = bound {
                    assert_eq!(
                        n, tosses,
                        "{ball:?}: unconfirmed tracks {lead} s before the catch"
                    );
                    assert!(rms < bound, "{ball:?}, {lead} s: {rms} m");
                }
            }
        }
    }

    #[test]
    fn the_track_recovers_after_five_missed_frames() {
        // Frames 6-10 of the flight are missing; three frames later the position is back
        // within its usual error, and the covariance has shrunk again.
        let (cam, ball) = (camera(), Ball::Light);
        let mut rng = Rng::new(3);
        let t = toss(ball, &mut rng);
        let flight = Ballistic::for_ball(ball);
        let mut cam = cam;
        cam.miss_probability = 0.0;
        let dets = detections(&cam, ball, &t, &mut rng);
        let mut tracker = BallTracker::new(TrackerConfig::new(cam.clone(), ball));
        let mut spread_after_gap = 0.0;
        for (k, d) in dets.iter().enumerate() {
            if (6..11).contains(&k) {
                continue;
            }
            assert_ne!(
                tracker.update(d).unwrap(),
                UpdateOutcome::Rejected,
                "frame {k}"
            );
            let e = tracker.estimate().unwrap();
            let spread = e.covariance.fixed_view::<3, 3>(0, 0).trace().sqrt();
            if k == 11 {
                spread_after_gap = spread;
            }
            if k == 14 {
                let truth = flight.propagate(t.p0, t.v0, e.time).0;
                assert!(
                    (e.position - truth).norm() < 0.006,
                    "{}",
                    (e.position - truth).norm()
                );
                assert!(spread < spread_after_gap, "{spread} vs {spread_after_gap}");
            }
        }
        assert!(dets.len() > 14);
    }

    #[test]
    fn an_outlier_half_a_metre_off_is_rejected_and_changes_nothing() {
        let (mut cam, ball) = (camera(), Ball::Tennis);
        cam.miss_probability = 0.0;
        let mut rng = Rng::new(8);
        let t = toss(ball, &mut rng);
        let dets = detections(&cam, ball, &t, &mut rng);
        let mut tracker = BallTracker::new(TrackerConfig::new(cam.clone(), ball));
        for d in &dets[..8] {
            tracker.update(d).unwrap();
        }
        let before = *tracker.estimate().unwrap();
        // The next exposure sees "the ball" 0.5 m off along the base's y axis.
        let flight = Ballistic::for_ball(ball);
        let time = dets[8].captured_at;
        let wrong = flight.propagate(t.p0, t.v0, time).0 + Vector3::new(0.0, 0.5, 0.0);
        let (pixel, depth) = cam.ideal(&wrong, ball.radius()).unwrap();
        let outlier = Detection {
            captured_at: time,
            available_at: time + 0.04,
            pixel,
            depth,
            confidence: 0.9,
        };
        assert_eq!(tracker.update(&outlier).unwrap(), UpdateOutcome::Rejected);
        assert_eq!(tracker.rejected_total, 1);
        assert_eq!(*tracker.estimate().unwrap(), before);
        // The track goes on with the true detections.
        assert_eq!(tracker.update(&dets[8]).unwrap(), UpdateOutcome::Accepted);
        // Detections out of exposure order are refused with a message.
        let err = tracker.update(&dets[2]).unwrap_err().to_string();
        assert!(err.contains("exposure order"), "{err}");
    }

    #[test]
    fn a_ball_that_was_not_in_free_flight_restarts_the_track() {
        // The track starts on the ball still in the hand (held still at the release point
        // for 0.1 s), then follows the flight: the first flight detections disagree with
        // a resting ball, and after three rejections the track restarts and confirms.
        let (mut cam, ball) = (camera(), Ball::Light);
        cam.miss_probability = 0.0;
        let mut rng = Rng::new(21);
        let t = toss(ball, &mut rng);
        let mut tracker = BallTracker::new(TrackerConfig::new(cam.clone(), ball));
        for time in cam.exposures(-0.1, 0.0) {
            let d = cam
                .observe(time, &t.p0, ball.radius(), &[], &mut rng)
                .unwrap();
            tracker.update(&d).unwrap();
        }
        let mut outcomes = vec![];
        for d in detections(&cam, ball, &t, &mut rng) {
            outcomes.push(tracker.update(&d).unwrap());
        }
        // The flight disagrees with a resting ball: rejected, then restarted from it.
        assert!(outcomes.contains(&UpdateOutcome::Restarted), "{outcomes:?}");
        assert!(tracker.confirmed());
        let i = tracker.intercept_height(t.catch_z).unwrap();
        assert!(
            (i.position - t.catch_p).norm() < 0.01,
            "{}",
            (i.position - t.catch_p).norm()
        );
    }
}
