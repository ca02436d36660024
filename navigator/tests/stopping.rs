//! The navigator's part of the stopping contract (ARCHITECTURE.md, "The
//! stopping contract"): it drives only on fresh frames, stops on a frame too
//! old or not newer than the last one it used, says why in its debug record,
//! and keeps integrating odometry meanwhile.

use glam::Vec3;
use navigator::geometry::{CameraIntrinsics, CameraModel, robot_from_camera_pan_tilt};
use navigator::image::{DepthImage, RgbImage};
use navigator::perception::{Detection, LitterClass, LitterDetector, PerceptionError, SensorDepth};
use navigator::sweep::SweepConfig;
use navigator::{
    DriveModel, Frame, FrameRefusal, Navigator, NavigatorConfig, Perception, RobotModel, SensorInput, Task,
    WheelEncoders,
};

/// A litter detector that never sees any (a test double).
struct NoLitter;

impl LitterDetector for NoLitter {
    fn name(&self) -> &str {
        "none (test double)"
    }
    fn detect(&mut self, _frame: &Frame) -> Result<Vec<Detection<LitterClass>>, PerceptionError> {
        Ok(Vec::new())
    }
}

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

fn camera() -> CameraModel {
    CameraModel {
        intrinsics: CameraIntrinsics::from_hfov(160, 120, std::f32::consts::FRAC_PI_3),
        robot_from_camera: robot_from_camera_pan_tilt(Vec3::new(0.1, 0.0, 0.3), 0.0, -0.21),
    }
}

/// Optical-axis depth of open floor up to a far wall 6 m ahead.
fn open_floor(camera: &CameraModel) -> DepthImage {
    let k = camera.intrinsics;
    let mut d = DepthImage::filled(k.width_px, k.height_px, 0.0);
    let o = Vec3::from(camera.robot_from_camera.translation);
    for v in 0..k.height_px {
        for u in 0..k.width_px {
            let dir = camera
                .robot_from_camera
                .transform_vector3(k.ray(u as f32 + 0.5, v as f32 + 0.5));
            let mut t = (6.0 - o.x) / dir.x.max(1e-6);
            if dir.z < 0.0 {
                t = t.min(-o.z / dir.z);
            }
            d.pixels_mut()[(v * k.width_px + u) as usize] = t;
        }
    }
    d
}

fn navigator() -> Navigator {
    let robot = RobotModel {
        drive: kobuki(),
        body_radius_m: 0.176,
        body_height_m: 0.4,
        intake: Some([[-0.05, -0.12], [0.12, 0.12]]),
    };
    let perception = Perception {
        litter: Some(Box::new(NoLitter)),
        wall_objects: None,
        segmenter: None,
        depth: Box::new(SensorDepth { repair: None }),
    };
    Navigator::new(
        robot,
        Task::Sweep(SweepConfig::default()),
        NavigatorConfig::default(),
        perception,
    )
    .expect("a sweep with a litter detector and an intake")
}

fn frame(seq: u64, stamp_secs: f64) -> Frame {
    let cam = camera();
    let k = cam.intrinsics;
    Frame {
        seq,
        stamp_secs,
        rgb: RgbImage::filled(k.width_px, k.height_px, [128, 128, 128]),
        depth: Some(open_floor(&cam)),
        intrinsics: k,
        robot_from_camera: cam.robot_from_camera,
    }
}

fn ticks(t: u16) -> WheelEncoders {
    WheelEncoders {
        left_ticks: t,
        right_ticks: t,
    }
}

/// Steps on fresh 10 Hz frames until the navigator moves the wheels.
fn drive_off(nav: &mut Navigator) -> u64 {
    for seq in 0..100u64 {
        let t = seq as f64 * 0.1;
        let f = frame(seq, t);
        let out = nav
            .step(SensorInput {
                frame: &f,
                encoders: ticks(0),
                now_secs: t,
            })
            .expect("a valid frame");
        assert!(nav.debug().refused.is_none());
        if out.command.left_wheel_radps.abs() + out.command.right_wheel_radps.abs() > 0.1 {
            return seq;
        }
    }
    panic!("the navigator never moved on open floor");
}

#[test]
fn a_frame_older_than_the_limit_stops_the_robot_and_says_why() {
    let mut nav = navigator();
    let seq = drive_off(&mut nav);
    let max_age = NavigatorConfig::default().max_frame_age_secs;
    // The next frame arrives late: captured when it should be, handed over
    // later than the limit allows.
    let captured = (seq + 1) as f64 * 0.1;
    let f = frame(seq + 1, captured);
    let out = nav
        .step(SensorInput {
            frame: &f,
            encoders: ticks(0),
            now_secs: captured + max_age + 0.05,
        })
        .expect("a late frame is refused, not an error");
    assert_eq!(out.command.v_mps, 0.0);
    assert_eq!(out.command.w_radps, 0.0);
    assert_eq!(out.command.left_wheel_radps, 0.0);
    assert_eq!(out.command.right_wheel_radps, 0.0);
    match nav.debug().refused {
        Some(FrameRefusal::Stale { age_secs }) => assert!((age_secs - max_age - 0.05).abs() < 1e-9),
        other => panic!("expected a stale-frame refusal, got {other:?}"),
    }
    // A fresh frame after it is driven on again.
    let t = captured + max_age + 0.1;
    let f = frame(seq + 2, t);
    nav.step(SensorInput {
        frame: &f,
        encoders: ticks(0),
        now_secs: t,
    })
    .expect("fresh frame");
    assert!(nav.debug().refused.is_none());
}

#[test]
fn a_frozen_camera_stops_the_robot_at_once_and_odometry_still_counts() {
    let mut nav = navigator();
    let seq = drive_off(&mut nav);
    let last = frame(seq, seq as f64 * 0.1);
    // The camera freezes: the same frame, capture time and all, again and again,
    // while the wheels still turn (the base coasts to a stop).
    for i in 1..=10u16 {
        let now = seq as f64 * 0.1 + f64::from(i) * 0.1;
        let out = nav
            .step(SensorInput {
                frame: &last,
                encoders: ticks(i * 20),
                now_secs: now,
            })
            .expect("a repeated frame is refused, not an error");
        assert_eq!((out.command.v_mps, out.command.w_radps), (0.0, 0.0), "step {i}");
        let refusal = nav.debug().refused.expect("refused");
        let age = now - last.stamp_secs;
        match refusal {
            FrameRefusal::NotNewer { .. } => assert!(age <= NavigatorConfig::default().max_frame_age_secs + 1e-9),
            FrameRefusal::Stale { .. } => assert!(age > NavigatorConfig::default().max_frame_age_secs),
        }
    }
    let expected_m = 200.0 * std::f64::consts::TAU * 0.035 / 2578.33;
    let moved = nav.odometry().odom_from_robot.x_m;
    assert!(
        (moved - expected_m).abs() < 1e-6,
        "odometry {moved} m, wheels turned {expected_m} m"
    );
}

#[test]
fn a_clock_that_runs_backwards_or_a_frame_from_the_future_is_an_error() {
    let mut nav = navigator();
    let f = frame(0, 1.0);
    let input = |now_secs| SensorInput {
        frame: &f,
        encoders: ticks(0),
        now_secs,
    };
    assert!(nav.step(input(0.5)).is_err(), "captured after the step's time");
    assert!(nav.step(input(1.0)).is_ok());
    let g = frame(1, 0.9);
    assert!(
        nav.step(SensorInput {
            frame: &g,
            encoders: ticks(0),
            now_secs: 0.95,
        })
        .is_err(),
        "the clock went backwards"
    );
    assert!(nav.step(input(f64::NAN)).is_err());
}
