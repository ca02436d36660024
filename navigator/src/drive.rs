//! Differential-drive kinematics, command limits and wheel odometry.

use serde::{Deserialize, Serialize};

use crate::geometry::{Pose2, wrap_angle};

/// What the navigator knows about the robot's base.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DriveModel {
    pub wheel_radius_m: f64,
    pub wheel_separation_m: f64,
    /// Magnitude limit on each wheel's angular speed.
    pub max_wheel_speed_radps: f64,
    /// Magnitude limit on each wheel's angular acceleration.
    pub max_wheel_accel_radps2: f64,
    /// Forward speed limit of the base (below what the wheels allow).
    pub max_speed_mps: f64,
    /// Yaw-rate limit of the base.
    pub max_yaw_rate_radps: f64,
    /// Encoder ticks per wheel revolution.
    pub encoder_ticks_per_rev: f64,
}

/// A velocity command for the base, and the wheel speeds that realise it.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct WheelCommand {
    pub v_mps: f64,
    pub w_radps: f64,
    pub left_wheel_radps: f64,
    pub right_wheel_radps: f64,
}

impl WheelCommand {
    pub const STOP: Self = Self {
        v_mps: 0.0,
        w_radps: 0.0,
        left_wheel_radps: 0.0,
        right_wheel_radps: 0.0,
    };
}

impl DriveModel {
    /// Wheel angular speeds `(left, right)` for body velocity `(v, w)`.
    pub fn wheel_speeds(&self, v_mps: f64, w_radps: f64) -> (f64, f64) {
        let half = 0.5 * self.wheel_separation_m;
        (
            (v_mps - w_radps * half) / self.wheel_radius_m,
            (v_mps + w_radps * half) / self.wheel_radius_m,
        )
    }

    /// Body velocity `(v, w)` from wheel angular speeds.
    pub fn body_velocity(&self, left_radps: f64, right_radps: f64) -> (f64, f64) {
        let r = self.wheel_radius_m;
        (
            0.5 * r * (left_radps + right_radps),
            r * (right_radps - left_radps) / self.wheel_separation_m,
        )
    }

    /// Clamps `(v, w)` to the base limits, then scales both wheels down by one
    /// factor when a wheel would exceed its speed limit, which keeps the
    /// commanded curvature. Non-finite inputs become a stop.
    pub fn limit(&self, v_mps: f64, w_radps: f64) -> WheelCommand {
        if !v_mps.is_finite() || !w_radps.is_finite() {
            return WheelCommand::STOP;
        }
        let v = v_mps.clamp(-self.max_speed_mps, self.max_speed_mps);
        let w = w_radps.clamp(-self.max_yaw_rate_radps, self.max_yaw_rate_radps);
        let (l, r) = self.wheel_speeds(v, w);
        let peak = l.abs().max(r.abs());
        let scale = if peak > self.max_wheel_speed_radps {
            self.max_wheel_speed_radps / peak
        } else {
            1.0
        };
        let (l, r) = (l * scale, r * scale);
        let (v, w) = self.body_velocity(l, r);
        WheelCommand {
            v_mps: v,
            w_radps: w,
            left_wheel_radps: l,
            right_wheel_radps: r,
        }
    }

    /// Distance needed to stop from `speed_mps` at the wheel acceleration limit.
    pub fn stopping_distance_m(&self, speed_mps: f64) -> f64 {
        let a = self.max_wheel_accel_radps2 * self.wheel_radius_m;
        if a <= 0.0 {
            return f64::INFINITY;
        }
        speed_mps * speed_mps / (2.0 * a)
    }
}

/// Raw encoder counters as the base reports them: 16-bit, wrapping.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct WheelEncoders {
    pub left_ticks: u16,
    pub right_ticks: u16,
}

/// Odometry estimate at one instant, in the `odom` frame.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Odometry {
    pub stamp_secs: f64,
    pub odom_from_robot: Pose2,
    pub v_mps: f64,
    pub w_radps: f64,
}

/// Integrates wrapping encoder counters into a planar pose (exact arcs).
#[derive(Clone, Debug)]
pub struct OdometryIntegrator {
    model: DriveModel,
    last: Option<(f64, WheelEncoders)>,
    odom: Odometry,
    rejected: u64,
}

impl OdometryIntegrator {
    pub fn new(model: DriveModel) -> Self {
        Self {
            model,
            last: None,
            odom: Odometry::default(),
            rejected: 0,
        }
    }

    /// Readings refused so far as implausible (see [`Self::update`]).
    pub fn rejected_readings(&self) -> u64 {
        self.rejected
    }

    /// Whether a wheel's count change over `dt_secs` is one the wheel can
    /// make: at most 1.5 times its top speed, plus a few ticks of
    /// quantisation. A counter that skips (a glitch, a reset, a wrap at the
    /// wrong moment) moves by far more.
    fn plausible(&self, delta_ticks: i16, dt_secs: f64) -> bool {
        let ticks_per_rad = self.model.encoder_ticks_per_rev / std::f64::consts::TAU;
        let most = 1.5 * self.model.max_wheel_speed_radps * ticks_per_rad * dt_secs.max(0.0) + 4.0;
        f64::from(delta_ticks).abs() <= most
    }

    /// Folds in one encoder reading taken at `stamp_secs`. The first reading
    /// only sets the reference. Readings must come often enough that no wheel
    /// turns more than half the counter range between two of them. A
    /// reading whose change no wheel could make in the time since the last
    /// good one is refused (counted in [`Self::rejected_readings`]): the pose
    /// holds, and the next reading is compared with the last good one, so a
    /// one-off glitch loses no motion.
    pub fn update(&mut self, stamp_secs: f64, encoders: WheelEncoders) -> Odometry {
        let Some((last_t, last_e)) = self.last else {
            self.last = Some((stamp_secs, encoders));
            self.odom.stamp_secs = stamp_secs;
            return self.odom;
        };
        let delta_l = encoders.left_ticks.wrapping_sub(last_e.left_ticks) as i16;
        let delta_r = encoders.right_ticks.wrapping_sub(last_e.right_ticks) as i16;
        if !(self.plausible(delta_l, stamp_secs - last_t) && self.plausible(delta_r, stamp_secs - last_t)) {
            self.rejected += 1;
            self.odom.stamp_secs = stamp_secs;
            return self.odom;
        }
        self.last = Some((stamp_secs, encoders));
        let ticks_to_m = std::f64::consts::TAU * self.model.wheel_radius_m / self.model.encoder_ticks_per_rev;
        let dl = f64::from(delta_l) * ticks_to_m;
        let dr = f64::from(delta_r) * ticks_to_m;
        let ds = 0.5 * (dl + dr);
        let dyaw = (dr - dl) / self.model.wheel_separation_m;
        let pose = self.odom.odom_from_robot;
        // Exact integration along a circular arc.
        let (dx, dy) = if dyaw.abs() < 1e-9 {
            (ds, 0.0)
        } else {
            let radius = ds / dyaw;
            (radius * dyaw.sin(), radius * (1.0 - dyaw.cos()))
        };
        let step = Pose2::new(dx, dy, dyaw);
        let mut next = pose.compose(&step);
        next.yaw_rad = wrap_angle(next.yaw_rad);
        let dt = stamp_secs - last_t;
        self.odom = Odometry {
            stamp_secs,
            odom_from_robot: next,
            v_mps: if dt > 0.0 { ds / dt } else { 0.0 },
            w_radps: if dt > 0.0 { dyaw / dt } else { 0.0 },
        };
        self.odom
    }

    pub fn odometry(&self) -> Odometry {
        self.odom
    }

    pub fn model(&self) -> &DriveModel {
        &self.model
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn kobuki() -> DriveModel {
        DriveModel {
            wheel_radius_m: 0.035,
            wheel_separation_m: 0.23,
            max_wheel_speed_radps: 20.0,
            max_wheel_accel_radps2: 30.0,
            max_speed_mps: 0.7,
            max_yaw_rate_radps: 3.0,
            encoder_ticks_per_rev: 2578.33,
        }
    }

    #[test]
    fn wheel_speed_roundtrip() {
        let m = kobuki();
        let (l, r) = m.wheel_speeds(0.3, 0.8);
        let (v, w) = m.body_velocity(l, r);
        assert!((v - 0.3).abs() < 1e-12 && (w - 0.8).abs() < 1e-12);
    }

    #[test]
    fn limit_keeps_curvature() {
        let m = kobuki();
        let c = m.limit(0.69, 3.0);
        assert!(c.left_wheel_radps.abs() <= 20.0 + 1e-9);
        assert!(c.right_wheel_radps.abs() <= 20.0 + 1e-9);
        assert!((c.w_radps / c.v_mps - 3.0 / 0.69).abs() < 1e-9);
        assert_eq!(m.limit(f64::NAN, 1.0), WheelCommand::STOP);
    }

    #[test]
    fn odometry_integrates_straight_and_wraps() {
        let m = kobuki();
        let mut odo = OdometryIntegrator::new(m);
        let mut ticks: u16 = 65000;
        odo.update(
            0.0,
            WheelEncoders {
                left_ticks: ticks,
                right_ticks: ticks,
            },
        );
        for i in 1..=100 {
            ticks = ticks.wrapping_add(100);
            odo.update(
                f64::from(i) * 0.01,
                WheelEncoders {
                    left_ticks: ticks,
                    right_ticks: ticks,
                },
            );
        }
        let expected = 100.0 * 100.0 * std::f64::consts::TAU * 0.035 / 2578.33;
        let p = odo.odometry().odom_from_robot;
        assert!((p.x_m - expected).abs() < 1e-9, "{} vs {}", p.x_m, expected);
        assert!(p.y_m.abs() < 1e-12 && p.yaw_rad.abs() < 1e-12);
    }

    #[test]
    fn a_counter_that_jumps_is_refused_without_losing_motion() {
        let m = kobuki();
        let (mut clean, mut glitched) = (OdometryIntegrator::new(m), OdometryIntegrator::new(m));
        let reading = |t: u16| WheelEncoders {
            left_ticks: t,
            right_ticks: t.wrapping_add(t / 8),
        };
        for i in 0..=50u16 {
            let t_secs = f64::from(i) * 0.1;
            let true_ticks = 20_000 + 40 * i;
            clean.update(t_secs, reading(true_ticks));
            // Reading 20 wraps half the counter range early; reading 30 reads 0
            // (a reset); both come back the next time.
            let shown = match i {
                20 => true_ticks.wrapping_add(32768),
                30 => 0,
                _ => true_ticks,
            };
            glitched.update(t_secs, reading(shown));
        }
        assert_eq!(clean.rejected_readings(), 0);
        assert_eq!(glitched.rejected_readings(), 2);
        let (a, b) = (clean.odometry().odom_from_robot, glitched.odometry().odom_from_robot);
        assert!(
            (a.x_m - b.x_m).abs() < 1e-9 && (a.y_m - b.y_m).abs() < 1e-9,
            "{a:?} vs {b:?}"
        );
        assert!((a.yaw_rad - b.yaw_rad).abs() < 1e-9);
    }
}
