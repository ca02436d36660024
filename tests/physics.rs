//! Physics contract of the simulated differential-drive base.

use std::path::Path;

use navigator::{DriveModel, Pose2, WheelCommand};
use sim::physics::{PhysicsConfig, RobotSim, SlipConfig};
use sim::robot::RobotSpec;
use sim::world::World;

fn open_room(extra: &str) -> World {
    let text = format!(
        r#"
[[rooms]]
name = "hall"
polygon = [[-10, -10], [10, -10], [10, 10], [-10, 10]]
{extra}
"#
    );
    World::from_str(&text, Path::new("inline.toml"), 1).expect("valid test world")
}

fn turtlebot() -> RobotSpec {
    RobotSpec::builtin("turtlebot2").expect("shipped").expect("valid")
}

fn command(drive: &DriveModel, v: f64, w: f64) -> WheelCommand {
    let (l, r) = drive.wheel_speeds(v, w);
    WheelCommand {
        v_mps: v,
        w_radps: w,
        left_wheel_radps: l,
        right_wheel_radps: r,
    }
}

#[test]
fn straight_drive_matches_kinematics() {
    let world = open_room("");
    let spec = turtlebot();
    let mut sim = RobotSim::new(&world, &spec, Pose2::new(-5.0, 0.0, 0.0), PhysicsConfig::default(), 0);
    sim.set_command(command(&spec.drive, 0.5, 0.0));
    sim.run_until(1.0); // past the acceleration ramp
    let a = sim.pose();
    sim.run_until(9.0);
    let b = sim.pose();
    let dist = ((b.x_m - a.x_m).powi(2) + (b.y_m - a.y_m).powi(2)).sqrt();
    assert!((dist - 4.0).abs() / 4.0 < 0.01, "drove {dist} m, expected 4.0");
    assert!(
        (b.yaw_rad - a.yaw_rad).abs() < 0.01,
        "heading drifted {}",
        b.yaw_rad - a.yaw_rad
    );
    assert!(b.y_m.abs() < 0.01);
}

#[test]
fn turn_in_place_matches_kinematics() {
    let world = open_room("");
    let spec = turtlebot();
    let mut sim = RobotSim::new(&world, &spec, Pose2::IDENTITY, PhysicsConfig::default(), 0);
    sim.set_command(command(&spec.drive, 0.0, 1.0));
    sim.run_until(1.0);
    let a = sim.pose();
    let mut turned = 0.0;
    let mut last = a.yaw_rad;
    while sim.time_secs() < 3.0 - 1e-9 {
        sim.step();
        let y = sim.pose().yaw_rad;
        turned += navigator::geometry::wrap_angle(y - last);
        last = y;
    }
    assert!((turned - 2.0).abs() / 2.0 < 0.01, "turned {turned} rad, expected 2.0");
    let b = sim.pose();
    let moved = ((b.x_m - a.x_m).powi(2) + (b.y_m - a.y_m).powi(2)).sqrt();
    assert!(moved < 0.005, "turning in place moved the base {moved} m");
}

#[test]
fn constant_twist_traces_arc_of_radius_v_over_w() {
    let world = open_room("");
    let spec = turtlebot();
    let (v, w) = (0.3, 0.6);
    let mut sim = RobotSim::new(&world, &spec, Pose2::IDENTITY, PhysicsConfig::default(), 0);
    sim.set_command(command(&spec.drive, v, w));
    sim.run_until(1.0);
    let mut pts = Vec::new();
    for k in 0..100 {
        sim.run_until(1.0 + 0.1 * f64::from(k));
        let p = sim.pose();
        pts.push((p.x_m, p.y_m));
    }
    // Algebraic circle fit (Kasa): x^2 + y^2 + D x + E y + F = 0.
    let (mut sxx, mut sxy, mut syy, mut sx, mut sy, mut n) = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
    let (mut sxz, mut syz, mut sz) = (0.0, 0.0, 0.0);
    for &(x, y) in &pts {
        let z = x * x + y * y;
        sxx += x * x;
        sxy += x * y;
        syy += y * y;
        sx += x;
        sy += y;
        n += 1.0;
        sxz += x * z;
        syz += y * z;
        sz += z;
    }
    // Solve [sxx sxy sx; sxy syy sy; sx sy n] [D E F]^T = -[sxz syz sz]^T by Cramer's rule.
    let m = [[sxx, sxy, sx], [sxy, syy, sy], [sx, sy, n]];
    let rhs = [-sxz, -syz, -sz];
    let det3 = |m: [[f64; 3]; 3]| {
        m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1]) - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
            + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
    };
    let d = det3(m);
    let mut sol = [0.0; 3];
    for (c, s) in sol.iter_mut().enumerate() {
        let mut mc = m;
        for r in 0..3 {
            mc[r][c] = rhs[r];
        }
        *s = det3(mc) / d;
    }
    let (cx, cy) = (-sol[0] / 2.0, -sol[1] / 2.0);
    let radius = (cx * cx + cy * cy - sol[2]).sqrt();
    let expected = v / w;
    assert!(
        (radius - expected).abs() / expected < 0.01,
        "arc radius {radius}, expected {expected}"
    );
}

#[test]
fn full_speed_into_wall_stops_at_the_wall() {
    // Wall face at x = 1.0 (a 2 cm thin wall, to make tunnelling likely if CCD failed).
    let world = open_room(
        r#"
[[walls]]
name = "thin"
from = [1.01, -3.0]
to = [1.01, 3.0]
thickness_m = 0.02
"#,
    );
    let spec = turtlebot();
    let mut sim = RobotSim::new(&world, &spec, Pose2::new(-1.0, 0.0, 0.0), PhysicsConfig::default(), 0);
    sim.set_command(command(&spec.drive, spec.drive.max_speed_mps, 0.0));
    sim.run_until(6.0);
    let p = sim.pose();
    let gap = 1.0 - (p.x_m + f64::from(spec.body_radius_m));
    assert!(gap < 0.01, "stopped {gap} m short of the wall");
    assert!(gap > -0.005, "penetrated {} m into the wall", -gap);
    assert!(
        sim.max_penetration_m() < 0.005,
        "max penetration {} m",
        sim.max_penetration_m()
    );
    assert_eq!(
        sim.collisions().len(),
        1,
        "one contact with the wall: {:?}",
        sim.collisions()
    );
    assert_eq!(sim.collisions()[0].name, "thin");
}

#[test]
fn driving_over_litter_collects_it_and_passing_does_not() {
    let world = open_room(
        r#"
[[litter]]
class = "paper"
position = [1.0, 0.0]
[[litter]]
class = "peel"
position = [1.0, 0.6]
"#,
    );
    let spec = turtlebot();
    let mut sim = RobotSim::new(&world, &spec, Pose2::IDENTITY, PhysicsConfig::default(), 0);
    sim.set_command(command(&spec.drive, 0.4, 0.0));
    sim.run_until(6.0);
    let l = sim.litter();
    let t = l[0].collected_at_secs.expect("litter in the path is collected");
    assert!(t > 1.5 && t < 4.0, "collected at {t}");
    assert!(
        l[1].collected_at_secs.is_none(),
        "litter 0.6 m to the side is left alone"
    );
    assert!(sim.collisions().is_empty(), "litter does not stop the robot");
}

fn noisy_run(seed: u64) -> u64 {
    let world = open_room("[[litter_scatter]]\nmin = [-3, -3]\nmax = [3, 3]\ncount = 10\n");
    let spec = turtlebot();
    let cfg = PhysicsConfig {
        slip: SlipConfig {
            left: 0.01,
            right: 0.0,
            noise_std: 0.02,
        },
        ..PhysicsConfig::default()
    };
    let mut sim = RobotSim::new(&world, &spec, Pose2::IDENTITY, cfg, seed);
    for k in 0..40 {
        let w = if k % 2 == 0 { 0.8 } else { -0.5 };
        sim.set_command(command(&spec.drive, 0.4, w));
        sim.run_until(0.25 * f64::from(k + 1));
    }
    sim.state_hash()
}

#[test]
fn same_seed_is_bit_identical_and_seeds_differ() {
    assert_eq!(noisy_run(7), noisy_run(7));
    assert_ne!(noisy_run(7), noisy_run(8));
}

#[test]
fn odometry_follows_ground_truth_without_slip_and_drifts_with_it() {
    let world = open_room("");
    let spec = turtlebot();
    for (slip, expect_close) in [(0.0, true), (0.05, false)] {
        let cfg = PhysicsConfig {
            slip: SlipConfig {
                left: slip,
                right: 0.0,
                noise_std: 0.0,
            },
            ..PhysicsConfig::default()
        };
        let mut sim = RobotSim::new(&world, &spec, Pose2::IDENTITY, cfg, 0);
        let mut odo = navigator::OdometryIntegrator::new(spec.drive);
        odo.update(0.0, sim.encoders());
        sim.set_command(command(&spec.drive, 0.3, 0.2));
        for k in 1..=100 {
            sim.run_until(0.05 * f64::from(k));
            odo.update(sim.time_secs(), sim.encoders());
        }
        let gt = sim.pose();
        let est = odo.odometry().odom_from_robot;
        let err = ((gt.x_m - est.x_m).powi(2) + (gt.y_m - est.y_m).powi(2)).sqrt();
        if expect_close {
            assert!(err < 0.005, "odometry error {err} m without slip");
        } else {
            assert!(err > 0.02, "5 % slip should show up in odometry, error only {err} m");
        }
    }
}

/// Whatever pushes the robot counts as touching it: driving past a chair at
/// lateral gaps from 3 cm of overlap to 3 cm of clearance, whenever the
/// chair turns or shifts the robot off its commanded straight line, the run
/// records a collision with the chair (and a clear pass records none).
#[test]
fn anything_that_pushes_the_robot_is_a_collision() {
    let spec = turtlebot();
    let r = f64::from(spec.body_radius_m);
    let mut pushed_runs = 0;
    for i in 0..=12 {
        let gap = -0.03 + 0.005 * f64::from(i);
        let y = 0.225 + r + gap;
        let world = open_room(&format!(
            "[[obstacles]]\nclass = \"chair\"\nposition = [0.0, {y:.4}]\nyaw_rad = 0.0\nsize_m = [0.45, 0.45, 0.85]\n"
        ));
        let cfg = PhysicsConfig {
            slip: SlipConfig::default(),
            ..PhysicsConfig::default()
        };
        let mut sim = RobotSim::new(&world, &spec, Pose2::new(-1.5, 0.0, 0.0), cfg, 0);
        sim.set_command(command(&spec.drive, 0.3, 0.0));
        sim.run_until(10.0);
        let p = sim.pose();
        let pushed = p.y_m.abs() > 1e-3 || p.yaw_rad.abs() > 1e-3;
        let touched = sim.collisions().iter().any(|c| c.class == "chair");
        eprintln!(
            "gap {gap:+.3}: pose ({:.4}, {:.4}, {:.4}) collisions {:?}",
            p.x_m,
            p.y_m,
            p.yaw_rad,
            sim.collisions().len()
        );
        pushed_runs += usize::from(pushed);
        assert_eq!(
            pushed, touched,
            "gap {gap:+.3} m: pushed {pushed}, collision recorded {touched}"
        );
    }
    assert!(pushed_runs > 0, "some gaps must make contact");
}

/// The base's watchdog: with no fresh command for `watchdog_secs`, the wheels
/// stop within the motors' deceleration, so the robot stops within
/// `v * watchdog + v^2 / (2 a)` of where the last command reached it.
#[test]
fn no_fresh_command_stops_the_wheels_within_the_watchdog_time() {
    let world = open_room("");
    let spec = turtlebot();
    let watchdog_secs = 0.5;
    let mut sim = RobotSim::new(&world, &spec, Pose2::new(-5.0, 0.0, 0.0), PhysicsConfig::default(), 0);
    sim.set_watchdog_secs(watchdog_secs);
    let v = 0.3;
    // Fresh commands every 0.1 s keep the robot going...
    let mut silent_from = 0.0;
    let mut last = sim.pose();
    for i in 1..=20 {
        silent_from = sim.time_secs();
        last = sim.pose();
        sim.set_command(command(&spec.drive, v, 0.0));
        sim.run_until(f64::from(i) * 0.1);
    }
    assert!(sim.watchdog_stops_secs().is_empty(), "{:?}", sim.watchdog_stops_secs());
    let (speed, _) = sim.velocity();
    assert!((speed - v).abs() < 0.01, "cruising at {speed} m/s");
    // ...then they stop coming.
    sim.run_until(silent_from + watchdog_secs - 0.01);
    assert!(
        sim.velocity().0 > v - 0.01,
        "the base must not stop before its watchdog time"
    );
    sim.run_until(silent_from + 3.0);
    let stops = sim.watchdog_stops_secs().to_vec();
    assert_eq!(stops.len(), 1, "{stops:?}");
    assert!(stops[0] - silent_from <= watchdog_secs + 0.011, "stopped at {stops:?}");
    let (speed, yaw_rate) = sim.velocity();
    assert!(speed.abs() < 1e-6 && yaw_rate.abs() < 1e-6, "still moving: {speed} m/s");
    let decel_mps2 = spec.drive.max_wheel_accel_radps2 * spec.drive.wheel_radius_m;
    let bound_m = v * (watchdog_secs + 0.01) + v * v / (2.0 * decel_mps2) + 0.005;
    let p = sim.pose();
    let coasted_m = (p.x_m - last.x_m).hypot(p.y_m - last.y_m);
    assert!(
        coasted_m <= bound_m,
        "coasted {coasted_m} m, stopping distance {bound_m} m"
    );
    assert!(coasted_m > v * watchdog_secs * 0.9, "coasted only {coasted_m} m");
}
