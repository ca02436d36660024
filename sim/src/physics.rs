//! Rapier simulation of a differential-drive robot in a world.
//!
//! The chassis is a dynamic Rapier body locked to the floor plane. Each fixed
//! step, the wheel motors move towards their commanded angular velocities
//! within the acceleration and speed limits; the floor contact turns wheel
//! rim speed into ground speed, less a configurable slip; the resulting body
//! velocity is handed to Rapier, whose contact solver stops the chassis at
//! walls, fixtures and obstacles (with CCD against tunnelling). The encoders
//! count wheel rotation, so slip and pushing against a wall show up as
//! odometry error, as on a real base. Litter is not a physics body: it is
//! collected when its centre passes under the intake.

use std::collections::BTreeSet;

use glam::{EulerRot, Mat3, Quat, Vec2, Vec3};
use navigator::{Pose2, WheelCommand, WheelEncoders};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use rapier3d::prelude::*;
use serde::{Deserialize, Serialize};

use crate::robot::{CleaningTool, RobotSpec};
use crate::scene::Shape;
use crate::world::{InstanceId, World};

/// Wheel-floor slip. Ground speed = rim speed x (1 - slip), per wheel.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SlipConfig {
    /// Steady slip of the left wheel (0 = none, 0.02 = 2 % short).
    #[serde(default)]
    pub left: f64,
    #[serde(default)]
    pub right: f64,
    /// Standard deviation of random slip added each step.
    #[serde(default)]
    pub noise_std: f64,
}

impl Default for SlipConfig {
    fn default() -> Self {
        Self {
            left: 0.0,
            right: 0.0,
            noise_std: 0.0,
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PhysicsConfig {
    /// Fixed physics step.
    pub dt_secs: f64,
    #[serde(default)]
    pub slip: SlipConfig,
}

impl Default for PhysicsConfig {
    fn default() -> Self {
        Self {
            dt_secs: 0.005,
            slip: SlipConfig::default(),
        }
    }
}

/// A litter item's state during a run.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct LitterState {
    pub instance: InstanceId,
    pub class: navigator::perception::LitterClass,
    pub x_m: f32,
    pub y_m: f32,
    pub collected_at_secs: Option<f64>,
}

/// The start of a contact between the chassis and something solid.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CollisionEvent {
    pub time_secs: f64,
    pub instance: InstanceId,
    pub name: String,
    pub class: String,
}

/// One robot in one world.
pub struct RobotSim {
    pw: PhysicsWorld,
    body: RigidBodyHandle,
    collider: ColliderHandle,
    spec: RobotSpec,
    config: PhysicsConfig,
    instance_names: Vec<(String, String)>,
    /// Motor angular velocities `[left, right]`.
    motor_radps: [f64; 2],
    command: WheelCommand,
    /// When the last command was set, and how long the base waits for the next.
    command_at_secs: f64,
    watchdog_secs: f64,
    watchdog_stops_secs: Vec<f64>,
    wheel_angle_rad: [f64; 2],
    time_secs: f64,
    steps: u64,
    rng: ChaCha8Rng,
    slip_noise: Option<Normal<f64>>,
    /// Slip on top of the configured one (a slippery stretch of floor).
    extra_slip: f64,
    litter: Vec<LitterState>,
    touching: BTreeSet<InstanceId>,
    collisions: Vec<CollisionEvent>,
    max_penetration_m: f32,
    contact_steps: u64,
    path_length_m: f64,
    last_position: Vec2,
}

impl std::fmt::Debug for RobotSim {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RobotSim")
            .field("robot", &self.spec.name)
            .field("time_secs", &self.time_secs)
            .field("pose", &self.pose())
            .finish()
    }
}

fn collider_for_box(center: Vec3, yaw_rad: f32, half: Vec3, instance: InstanceId) -> Collider {
    ColliderBuilder::cuboid(half.x, half.y, half.z)
        .translation(center)
        .rotation(Vec3::new(0.0, 0.0, yaw_rad))
        .user_data(u128::from(instance))
        .friction(0.3)
        .build()
}

impl RobotSim {
    /// Builds the physics scene and places the robot at `world_from_robot`.
    pub fn new(world: &World, spec: &RobotSpec, world_from_robot: Pose2, config: PhysicsConfig, seed: u64) -> Self {
        let mut pw = PhysicsWorld::new();
        pw.gravity = Vector::ZERO;
        pw.integration_parameters.dt = config.dt_secs as Real;
        let statics = pw.insert_body(RigidBodyBuilder::fixed());
        let add_static = |pw: &mut PhysicsWorld, c: Collider| {
            pw.colliders.insert_with_parent(c, statics, &mut pw.bodies);
        };
        for w in &world.walls {
            for r in w.piece_rects() {
                let yaw = r.axis_x.y.atan2(r.axis_x.x);
                add_static(
                    &mut pw,
                    collider_for_box(
                        Vec3::new(r.center.x, r.center.y, 0.5 * w.height_m),
                        yaw,
                        Vec3::new(r.half_extents.x, r.half_extents.y, 0.5 * w.height_m),
                        w.instance,
                    ),
                );
            }
        }
        // Fixtures and obstacles collide with exactly the solid parts the camera sees.
        for part in crate::scene::world_parts(world).iter().filter(|p| p.solid) {
            let c = match part.shape {
                Shape::Box { center, axes, half } => ColliderBuilder::cuboid(half.x, half.y, half.z).position(
                    Pose::from_parts(center, Quat::from_mat3(&Mat3::from_cols(axes[0], axes[1], axes[2]))),
                ),
                Shape::Cylinder {
                    base,
                    axis,
                    radius_base,
                    radius_top,
                    length,
                } => ColliderBuilder::cylinder(0.5 * length, radius_base.max(radius_top)).position(Pose::from_parts(
                    base + axis * (0.5 * length),
                    Quat::from_rotation_arc(Vec3::Y, axis),
                )),
                Shape::Sphere { center, radius } => ColliderBuilder::ball(radius).translation(center),
            };
            add_static(&mut pw, c.user_data(u128::from(part.instance)).friction(0.3).build());
        }
        let h = spec.body_height_m;
        let body = pw.insert_body(
            RigidBodyBuilder::dynamic()
                .translation(Vec3::new(
                    world_from_robot.x_m as f32,
                    world_from_robot.y_m as f32,
                    0.5 * h,
                ))
                .rotation(Vec3::new(0.0, 0.0, world_from_robot.yaw_rad as f32))
                .locked_axes(
                    LockedAxes::TRANSLATION_LOCKED_Z | LockedAxes::ROTATION_LOCKED_X | LockedAxes::ROTATION_LOCKED_Y,
                )
                .ccd_enabled(true)
                .can_sleep(false),
        );
        let collider = pw.colliders.insert_with_parent(
            ColliderBuilder::cylinder(0.5 * h, spec.body_radius_m)
                .rotation(Vec3::new(std::f32::consts::FRAC_PI_2, 0.0, 0.0))
                .mass(spec.mass_kg)
                .friction(0.3)
                .build(),
            body,
            &mut pw.bodies,
        );
        let litter = world
            .litter
            .iter()
            .map(|l| LitterState {
                instance: l.instance,
                class: l.class,
                x_m: l.position.x,
                y_m: l.position.y,
                collected_at_secs: None,
            })
            .collect();
        let slip_noise = (config.slip.noise_std > 0.0)
            .then(|| Normal::new(0.0, config.slip.noise_std).ok())
            .flatten();
        let instance_names = world
            .instances
            .iter()
            .map(|i| (i.name.clone(), i.class.name().to_string()))
            .collect();
        let start = Vec2::new(world_from_robot.x_m as f32, world_from_robot.y_m as f32);
        Self {
            pw,
            body,
            collider,
            spec: spec.clone(),
            config,
            instance_names,
            motor_radps: [0.0; 2],
            command: WheelCommand::STOP,
            command_at_secs: 0.0,
            watchdog_secs: f64::INFINITY,
            watchdog_stops_secs: Vec::new(),
            wheel_angle_rad: [0.0; 2],
            time_secs: 0.0,
            steps: 0,
            rng: ChaCha8Rng::seed_from_u64(seed ^ 0x005E_ED0F_5117),
            slip_noise,
            extra_slip: 0.0,
            litter,
            touching: BTreeSet::new(),
            collisions: Vec::new(),
            max_penetration_m: 0.0,
            contact_steps: 0,
            path_length_m: 0.0,
            last_position: start,
        }
    }

    pub fn spec(&self) -> &RobotSpec {
        &self.spec
    }

    pub fn dt_secs(&self) -> f64 {
        self.config.dt_secs
    }

    pub fn time_secs(&self) -> f64 {
        self.time_secs
    }

    pub fn steps(&self) -> u64 {
        self.steps
    }

    /// Sets the wheel angular velocities the motors track from the next step on.
    pub fn set_command(&mut self, command: WheelCommand) {
        self.command = command;
        self.command_at_secs = self.time_secs;
    }

    /// The base's watchdog: when no command has been set for `secs`, the
    /// motors are told to stop (and decelerate within their limits), as a
    /// real base does when its link goes quiet. Off (infinite) by default.
    pub fn set_watchdog_secs(&mut self, secs: f64) {
        self.watchdog_secs = if secs > 0.0 { secs } else { f64::INFINITY };
    }

    /// Times at which the watchdog stopped a moving command.
    pub fn watchdog_stops_secs(&self) -> &[f64] {
        &self.watchdog_stops_secs
    }

    /// Adds `slip` (0..=1) to both wheels' slip from the next step on.
    pub fn set_extra_slip(&mut self, slip: f64) {
        self.extra_slip = if slip.is_finite() { slip.clamp(0.0, 1.0) } else { 0.0 };
    }

    pub fn command(&self) -> WheelCommand {
        self.command
    }

    /// Ground-truth pose of the robot in the world.
    pub fn pose(&self) -> Pose2 {
        let b = &self.pw.bodies[self.body];
        let t = b.translation();
        let (yaw, _, _) = b.rotation().to_euler(EulerRot::ZYX);
        Pose2::new(f64::from(t.x), f64::from(t.y), f64::from(yaw))
    }

    /// Ground-truth body velocity `(forward, yaw rate)`.
    pub fn velocity(&self) -> (f64, f64) {
        let b = &self.pw.bodies[self.body];
        let yaw = self.pose().yaw_rad;
        let v = b.linvel();
        let fwd = f64::from(v.x) * yaw.cos() + f64::from(v.y) * yaw.sin();
        (fwd, f64::from(b.angvel().z))
    }

    /// The motors' current angular velocities `[left, right]`.
    pub fn wheel_speeds_radps(&self) -> [f64; 2] {
        self.motor_radps
    }

    /// Encoder counters as the base reports them (16-bit, wrapping).
    pub fn encoders(&self) -> WheelEncoders {
        let per_rad = self.spec.drive.encoder_ticks_per_rev / std::f64::consts::TAU;
        let ticks = |a: f64| ((a * per_rad).floor() as i64).rem_euclid(65536) as u16;
        WheelEncoders {
            left_ticks: ticks(self.wheel_angle_rad[0]),
            right_ticks: ticks(self.wheel_angle_rad[1]),
        }
    }

    pub fn litter(&self) -> &[LitterState] {
        &self.litter
    }

    pub fn collisions(&self) -> &[CollisionEvent] {
        &self.collisions
    }

    /// Deepest chassis penetration into anything solid seen so far.
    pub fn max_penetration_m(&self) -> f32 {
        self.max_penetration_m
    }

    /// Simulated time spent touching something solid.
    pub fn contact_time_secs(&self) -> f64 {
        self.contact_steps as f64 * self.config.dt_secs
    }

    /// Distance driven by the chassis (ground truth).
    pub fn path_length_m(&self) -> f64 {
        self.path_length_m
    }

    /// Instances the chassis touches right now.
    pub fn touching(&self) -> &BTreeSet<InstanceId> {
        &self.touching
    }

    /// Steps until the clock reaches `until_secs` (within half a step).
    pub fn run_until(&mut self, until_secs: f64) {
        while self.time_secs + 0.5 * self.config.dt_secs < until_secs {
            self.step();
        }
    }

    /// One fixed physics step.
    pub fn step(&mut self) {
        let dt = self.config.dt_secs;
        let d = self.spec.drive;
        if self.time_secs - self.command_at_secs > self.watchdog_secs && self.command != WheelCommand::STOP {
            self.command = WheelCommand::STOP;
            self.watchdog_stops_secs.push(self.time_secs);
        }
        // Motors: track the command within acceleration and speed limits.
        let target = [self.command.left_wheel_radps, self.command.right_wheel_radps];
        let max_dw = d.max_wheel_accel_radps2 * dt;
        for (m, t) in self.motor_radps.iter_mut().zip(target) {
            let t = if t.is_finite() { t } else { 0.0 };
            let t = t.clamp(-d.max_wheel_speed_radps, d.max_wheel_speed_radps);
            *m += (t - *m).clamp(-max_dw, max_dw);
        }
        // Floor contact: rim speed less slip.
        let mut ground = [0.0f64; 2];
        let base_slip = [self.config.slip.left, self.config.slip.right];
        for i in 0..2 {
            let noise = self.slip_noise.map(|n| n.sample(&mut self.rng)).unwrap_or(0.0);
            let slip = (base_slip[i] + noise + self.extra_slip).clamp(-0.5, 1.0);
            ground[i] = self.motor_radps[i] * d.wheel_radius_m * (1.0 - slip);
            self.wheel_angle_rad[i] += self.motor_radps[i] * dt;
        }
        let v = 0.5 * (ground[0] + ground[1]);
        let w = (ground[1] - ground[0]) / d.wheel_separation_m;
        let yaw = self.pose().yaw_rad;
        {
            let b = &mut self.pw.bodies[self.body];
            b.set_linvel(Vec3::new((v * yaw.cos()) as f32, (v * yaw.sin()) as f32, 0.0), true);
            b.set_angvel(Vec3::new(0.0, 0.0, w as f32), true);
        }
        self.pw.step();
        self.steps += 1;
        self.time_secs = self.steps as f64 * dt;
        self.update_contacts();
        self.update_litter();
        let p = self.pose();
        let pos = Vec2::new(p.x_m as f32, p.y_m as f32);
        self.path_length_m += f64::from(pos.distance(self.last_position));
        self.last_position = pos;
    }

    fn update_contacts(&mut self) {
        let mut now = BTreeSet::new();
        let mut deepest = 0.0f32;
        for pair in self.pw.narrow_phase.contact_pairs_with(self.collider) {
            let Some((_, contact)) = pair.find_deepest_contact() else {
                continue;
            };
            // Touching: the shapes meet (within 1 mm), or the solver pushed
            // on this pair this step. A speculative contact (the shapes
            // reported still apart) can carry an impulse, and that impulse
            // turns and stops the robot as a touch would. So it counts.
            let pushed = pair
                .manifolds()
                .iter()
                .any(|m| m.points.iter().any(|p| p.data.impulse > 0.0));
            if contact.dist > 1e-3 && !pushed {
                continue;
            }
            deepest = deepest.max(-contact.dist);
            let other = if pair.collider1 == self.collider {
                pair.collider2
            } else {
                pair.collider1
            };
            if let Some(c) = self.pw.colliders.get(other) {
                now.insert(c.user_data as InstanceId);
            }
        }
        self.max_penetration_m = self.max_penetration_m.max(deepest);
        if !now.is_empty() {
            self.contact_steps += 1;
        }
        for id in now.difference(&self.touching) {
            let (name, class) = self
                .instance_names
                .get(*id as usize)
                .cloned()
                .unwrap_or_else(|| (format!("#{id}"), "unknown".into()));
            self.collisions.push(CollisionEvent {
                time_secs: self.time_secs,
                instance: *id,
                name,
                class,
            });
        }
        self.touching = now;
    }

    fn update_litter(&mut self) {
        let CleaningTool::Intake { min_m, max_m } = self.spec.tool else {
            return;
        };
        let pose = self.pose();
        for l in self.litter.iter_mut().filter(|l| l.collected_at_secs.is_none()) {
            let p = pose.inverse_transform_point([f64::from(l.x_m), f64::from(l.y_m)]);
            if p[0] >= f64::from(min_m[0])
                && p[0] <= f64::from(max_m[0])
                && p[1] >= f64::from(min_m[1])
                && p[1] <= f64::from(max_m[1])
            {
                l.collected_at_secs = Some(self.time_secs);
            }
        }
    }

    /// A hash of the complete dynamic state (FNV-1a over exact bit patterns):
    /// equal hashes mean bit-identical runs.
    pub fn state_hash(&self) -> u64 {
        let mut h = Fnv::default();
        let b = &self.pw.bodies[self.body];
        let t = b.translation();
        let q = b.rotation();
        for x in [t.x, t.y, t.z, q.x, q.y, q.z, q.w] {
            h.write(&x.to_bits().to_le_bytes());
        }
        for x in [b.linvel().x, b.linvel().y, b.angvel().z] {
            h.write(&x.to_bits().to_le_bytes());
        }
        for x in self.motor_radps.iter().chain(self.wheel_angle_rad.iter()) {
            h.write(&x.to_bits().to_le_bytes());
        }
        h.write(&self.steps.to_le_bytes());
        for l in &self.litter {
            h.write(&l.collected_at_secs.map(f64::to_bits).unwrap_or(u64::MAX).to_le_bytes());
        }
        for c in &self.collisions {
            h.write(&c.time_secs.to_bits().to_le_bytes());
            h.write(&c.instance.to_le_bytes());
        }
        h.finish()
    }
}

/// FNV-1a, 64-bit: a stable hash for state fingerprints.
#[derive(Debug, Clone)]
pub struct Fnv(u64);

impl Default for Fnv {
    fn default() -> Self {
        Fnv(0xcbf2_9ce4_8422_2325)
    }
}

impl Fnv {
    pub fn write(&mut self, bytes: &[u8]) {
        for b in bytes {
            self.0 ^= u64::from(*b);
            self.0 = self.0.wrapping_mul(0x0000_0100_0000_01b3);
        }
    }

    pub fn finish(&self) -> u64 {
        self.0
    }
}
