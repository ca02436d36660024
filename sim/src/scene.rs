//! Solid parts of fixtures and obstacles, shared by rendering and physics so
//! that what the camera sees is what the chassis bumps into.

use glam::{Vec2, Vec3};

use crate::world::{Fixture, FixtureClass, InstanceId, Obstacle, ObstacleClass, World};

/// Surface appearance of a part (resolved to a GPU material by the renderer).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Look {
    pub color: [f32; 3],
    pub color2: [f32; 3],
    pub texture: Tex,
    pub scale_m: f32,
}

/// Texture codes understood by the shader.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[repr(u32)]
pub enum Tex {
    Flat = 0,
    Paint = 1,
    Tiles = 2,
    Wood = 3,
    Carpet = 4,
    Concrete = 5,
    Picture = 6,
    Sign = 7,
    Clock = 8,
    Glass = 9,
    Cardboard = 10,
    Paper = 11,
    Wrapper = 12,
    Peel = 13,
    Foliage = 14,
    Metal = 15,
}

impl Look {
    pub const fn new(color: [f32; 3], color2: [f32; 3], texture: Tex, scale_m: f32) -> Self {
        Self {
            color,
            color2,
            texture,
            scale_m,
        }
    }

    pub const fn flat(color: [f32; 3]) -> Self {
        Self::new(color, color, Tex::Flat, 1.0)
    }
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Shape {
    /// Oriented box: `axes` are unit vectors, `half` the half extents along them.
    Box { center: Vec3, axes: [Vec3; 3], half: Vec3 },
    /// Frustum from `base` along unit `axis` for `length`, radii at both ends.
    Cylinder {
        base: Vec3,
        axis: Vec3,
        radius_base: f32,
        radius_top: f32,
        length: f32,
    },
    /// Sphere (visual only).
    Sphere { center: Vec3, radius: f32 },
}

impl Shape {
    /// Height of the shape's lowest point (a frustum's lowest axis end).
    pub fn lowest_z_m(&self) -> f32 {
        match *self {
            Shape::Box { center, axes, half } => center.z - (0..3).map(|k| axes[k].z.abs() * half[k]).sum::<f32>(),
            Shape::Cylinder { base, axis, length, .. } => base.z.min(base.z + axis.z * length),
            Shape::Sphere { center, radius } => center.z - radius,
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Part {
    pub shape: Shape,
    pub look: Look,
    pub instance: InstanceId,
    /// Whether physics treats it as solid.
    pub solid: bool,
}

/// Deterministic per-instance pseudo-random number in `[0, 1)`.
pub fn hash01(instance: InstanceId, salt: u32) -> f32 {
    let mut x = instance.wrapping_mul(0x9E37_79B1) ^ salt.wrapping_mul(0x85EB_CA6B);
    x ^= x >> 15;
    x = x.wrapping_mul(0x2C1B_3C6D);
    x ^= x >> 12;
    x = x.wrapping_mul(0x297A_2D39);
    x ^= x >> 15;
    (x >> 8) as f32 / (1u32 << 24) as f32
}

fn pick<T: Copy>(options: &[T], instance: InstanceId, salt: u32) -> T {
    let i = (hash01(instance, salt) * options.len() as f32) as usize;
    options[i.min(options.len() - 1)]
}

/// A local frame on the floor: origin, x axis, y axis (z is up).
#[derive(Clone, Copy, Debug)]
struct Local {
    origin: Vec2,
    x: Vec2,
    y: Vec2,
}

impl Local {
    fn point(&self, p: Vec3) -> Vec3 {
        let q = self.origin + self.x * p.x + self.y * p.y;
        Vec3::new(q.x, q.y, p.z)
    }

    fn axes(&self) -> [Vec3; 3] {
        [self.x.extend(0.0), self.y.extend(0.0), Vec3::Z]
    }

    fn dir(&self, d: Vec3) -> Vec3 {
        (self.x * d.x + self.y * d.y).extend(d.z)
    }
}

struct PartList<'a> {
    out: &'a mut Vec<Part>,
    frame: Local,
    instance: InstanceId,
}

impl PartList<'_> {
    fn cuboid(&mut self, center: Vec3, half: Vec3, look: Look, solid: bool) {
        self.out.push(Part {
            shape: Shape::Box {
                center: self.frame.point(center),
                axes: self.frame.axes(),
                half,
            },
            look,
            instance: self.instance,
            solid,
        });
    }

    fn cylinder(&mut self, base: Vec3, axis: Vec3, r0: f32, r1: f32, length: f32, look: Look, solid: bool) {
        self.out.push(Part {
            shape: Shape::Cylinder {
                base: self.frame.point(base),
                axis: self.frame.dir(axis).normalize(),
                radius_base: r0,
                radius_top: r1,
                length,
            },
            look,
            instance: self.instance,
            solid,
        });
    }

    fn sphere(&mut self, center: Vec3, radius: f32, look: Look) {
        self.out.push(Part {
            shape: Shape::Sphere {
                center: self.frame.point(center),
                radius,
            },
            look,
            instance: self.instance,
            solid: false,
        });
    }
}

/// Colours of shelf items and pictures (a fixed palette keeps the material table small).
const ITEM_COLORS: [[f32; 3]; 16] = [
    [0.8, 0.2, 0.15],
    [0.15, 0.35, 0.75],
    [0.9, 0.75, 0.2],
    [0.2, 0.6, 0.3],
    [0.55, 0.3, 0.6],
    [0.9, 0.9, 0.85],
    [0.12, 0.12, 0.14],
    [0.6, 0.45, 0.3],
    [0.3, 0.7, 0.8],
    [0.85, 0.5, 0.2],
    [0.45, 0.45, 0.5],
    [0.7, 0.15, 0.4],
    [0.25, 0.25, 0.55],
    [0.75, 0.8, 0.5],
    [0.5, 0.2, 0.1],
    [0.95, 0.6, 0.65],
];

const METAL: Look = Look::new([0.55, 0.56, 0.58], [0.45, 0.46, 0.48], Tex::Metal, 0.05);
const DARK_METAL: Look = Look::new([0.12, 0.12, 0.13], [0.2, 0.2, 0.21], Tex::Metal, 0.05);
const WHITE_PLASTIC: Look = Look::flat([0.9, 0.9, 0.87]);
const BLACK: Look = Look::flat([0.06, 0.06, 0.06]);

fn wood(instance: InstanceId, salt: u32) -> Look {
    pick(
        &[
            Look::new([0.62, 0.44, 0.26], [0.45, 0.30, 0.17], Tex::Wood, 0.2),
            Look::new([0.40, 0.27, 0.17], [0.28, 0.18, 0.11], Tex::Wood, 0.2),
            Look::new([0.75, 0.62, 0.45], [0.62, 0.50, 0.35], Tex::Wood, 0.2),
        ],
        instance,
        salt,
    )
}

fn custom(color: Option<[f32; 3]>, fallback: Look) -> Look {
    match color {
        Some(c) => Look {
            color: c,
            color2: c.map(|x| x * 0.8),
            ..fallback
        },
        None => fallback,
    }
}

/// Parts of a wall fixture. Local frame: x along the wall, y out of the face, z up.
pub fn fixture_parts(f: &Fixture, out: &mut Vec<Part>) {
    let frame = Local {
        origin: f.face_center,
        x: f.along_dir,
        y: f.normal,
    };
    let mut p = PartList {
        out,
        frame,
        instance: f.instance,
    };
    let (w, h, d, m) = (f.width_m, f.height_m, f.protrusion_m.max(0.004), f.mount_height_m);
    let id = f.instance;
    match f.class {
        FixtureClass::Door => {
            let jamb = 0.05f32.min(0.15 * w);
            let frame_look = custom(f.color, pick(&[WHITE_PLASTIC, wood(id, 1)], id, 2));
            p.cuboid(
                Vec3::new(-0.5 * w + 0.5 * jamb, 0.5 * d, m + 0.5 * h),
                Vec3::new(0.5 * jamb, 0.5 * d, 0.5 * h),
                frame_look,
                true,
            );
            p.cuboid(
                Vec3::new(0.5 * w - 0.5 * jamb, 0.5 * d, m + 0.5 * h),
                Vec3::new(0.5 * jamb, 0.5 * d, 0.5 * h),
                frame_look,
                true,
            );
            p.cuboid(
                Vec3::new(0.0, 0.5 * d, m + h - 0.5 * jamb),
                Vec3::new(0.5 * w, 0.5 * d, 0.5 * jamb),
                frame_look,
                true,
            );
            let panel_d = 0.6 * d;
            let panel = custom(f.color, wood(id, 3));
            p.cuboid(
                Vec3::new(0.0, 0.5 * panel_d, m + 0.5 * (h - jamb)),
                Vec3::new(0.5 * w - jamb, 0.5 * panel_d, 0.5 * (h - jamb)),
                panel,
                true,
            );
            // Recessed panels: two thin darker slabs suggest the door's relief.
            let inset = Look {
                color: panel.color2,
                ..panel
            };
            for zc in [m + 0.3 * h, m + 0.72 * h] {
                p.cuboid(
                    Vec3::new(0.0, panel_d + 0.002, zc),
                    Vec3::new(0.33 * w - jamb, 0.002, 0.16 * h),
                    inset,
                    false,
                );
            }
            let hx = 0.5 * w - jamb - 0.1;
            p.cuboid(
                Vec3::new(hx, panel_d + 0.01, m + 1.0),
                Vec3::new(0.03, 0.01, 0.03),
                METAL,
                true,
            );
            p.cuboid(
                Vec3::new(hx - 0.04, panel_d + 0.045, m + 1.0),
                Vec3::new(0.065, 0.012, 0.01),
                METAL,
                true,
            );
        }
        FixtureClass::Window => {
            let t = 0.05f32.min(0.1 * w.min(h));
            let fl = custom(f.color, pick(&[WHITE_PLASTIC, DARK_METAL, wood(id, 4)], id, 5));
            p.cuboid(
                Vec3::new(-0.5 * w + 0.5 * t, 0.5 * d, m + 0.5 * h),
                Vec3::new(0.5 * t, 0.5 * d, 0.5 * h),
                fl,
                true,
            );
            p.cuboid(
                Vec3::new(0.5 * w - 0.5 * t, 0.5 * d, m + 0.5 * h),
                Vec3::new(0.5 * t, 0.5 * d, 0.5 * h),
                fl,
                true,
            );
            p.cuboid(
                Vec3::new(0.0, 0.5 * d, m + h - 0.5 * t),
                Vec3::new(0.5 * w, 0.5 * d, 0.5 * t),
                fl,
                true,
            );
            p.cuboid(
                Vec3::new(0.0, 0.5 * (d + 0.04), m + 0.5 * t),
                Vec3::new(0.5 * w + 0.03, 0.5 * (d + 0.04), 0.5 * t),
                fl,
                true,
            );
            p.cuboid(
                Vec3::new(0.0, 0.3 * d, m + 0.5 * h),
                Vec3::new(0.5 * w - t, 0.002, 0.5 * h - t),
                Look::new([0.55, 0.72, 0.85], [0.85, 0.92, 0.97], Tex::Glass, 1.0),
                false,
            );
            p.cuboid(
                Vec3::new(0.0, 0.45 * d, m + 0.5 * h),
                Vec3::new(0.015, 0.35 * d, 0.5 * h - t),
                fl,
                false,
            );
            p.cuboid(
                Vec3::new(0.0, 0.45 * d, m + 0.55 * h),
                Vec3::new(0.5 * w - t, 0.35 * d, 0.015),
                fl,
                false,
            );
        }
        FixtureClass::FireExtinguisher => {
            let r = 0.5 * w.min(d) * 0.95;
            let red = custom(
                f.color,
                Look::new([0.78, 0.05, 0.04], [0.6, 0.03, 0.03], Tex::Metal, 0.05),
            );
            let body_h = 0.78 * h;
            p.cylinder(Vec3::new(0.0, d - r, m), Vec3::Z, r, r, body_h, red, true);
            p.cylinder(
                Vec3::new(0.0, d - r, m + body_h),
                Vec3::Z,
                0.45 * r,
                0.3 * r,
                0.1 * h,
                BLACK,
                true,
            );
            p.cuboid(
                Vec3::new(0.0, d - r, m + body_h + 0.13 * h),
                Vec3::new(0.6 * r, 0.15 * r, 0.03 * h),
                BLACK,
                true,
            );
            // Hose down the side and a label band.
            p.cylinder(
                Vec3::new(0.9 * r, d - 0.6 * r, m + 0.25 * h),
                Vec3::new(0.1, 0.0, 1.0),
                0.12 * r,
                0.12 * r,
                0.62 * h,
                BLACK,
                false,
            );
            p.cylinder(
                Vec3::new(0.0, d - r, m + 0.35 * h),
                Vec3::Z,
                1.01 * r,
                1.01 * r,
                0.2 * h,
                Look::new([0.92, 0.9, 0.85], [0.1, 0.1, 0.1], Tex::Sign, 0.05),
                false,
            );
            p.cuboid(
                Vec3::new(0.0, 0.01, m + 0.6 * h),
                Vec3::new(0.5 * r, 0.01, 0.05),
                METAL,
                true,
            );
        }
        FixtureClass::SignBoard => {
            let look = custom(
                f.color,
                pick(
                    &[
                        Look::new([0.05, 0.55, 0.25], [0.95, 0.97, 0.95], Tex::Sign, 1.0),
                        Look::new([0.1, 0.25, 0.65], [0.95, 0.95, 0.97], Tex::Sign, 1.0),
                        Look::new([0.85, 0.1, 0.08], [0.97, 0.96, 0.95], Tex::Sign, 1.0),
                        Look::new([0.95, 0.8, 0.1], [0.08, 0.08, 0.08], Tex::Sign, 1.0),
                    ],
                    id,
                    6,
                ),
            );
            p.cuboid(
                Vec3::new(0.0, 0.5 * d, m + 0.5 * h),
                Vec3::new(0.5 * w, 0.5 * d, 0.5 * h),
                look,
                true,
            );
        }
        FixtureClass::PhotoFrame => {
            let border = 0.04f32.min(0.15 * w.min(h));
            let fl = custom(
                f.color,
                pick(&[wood(id, 7), BLACK, Look::flat([0.8, 0.68, 0.3])], id, 8),
            );
            p.cuboid(
                Vec3::new(0.0, 0.5 * d, m + 0.5 * h),
                Vec3::new(0.5 * w, 0.5 * d, 0.5 * h),
                fl,
                true,
            );
            let pic = Look::new(
                pick(&ITEM_COLORS, id, 9),
                pick(&ITEM_COLORS, id, 12),
                Tex::Picture,
                0.1 + 0.05 * (hash01(id, 15) * 4.0).floor(),
            );
            p.cuboid(
                Vec3::new(0.0, d + 0.001, m + 0.5 * h),
                Vec3::new(0.5 * w - border, 0.001, 0.5 * h - border),
                pic,
                false,
            );
        }
        FixtureClass::WallOrnament => {
            let variant = f
                .variant
                .as_deref()
                .unwrap_or(if hash01(id, 16) < 0.5 { "clock" } else { "light" });
            if variant == "light" {
                let base = custom(f.color, METAL);
                p.cuboid(
                    Vec3::new(0.0, 0.015, m + 0.5 * h),
                    Vec3::new(0.2 * w, 0.015, 0.2 * h),
                    base,
                    true,
                );
                p.cylinder(
                    Vec3::new(0.0, 0.0, m + 0.5 * h),
                    Vec3::Y,
                    0.04 * w,
                    0.04 * w,
                    0.6 * d,
                    base,
                    true,
                );
                p.sphere(
                    Vec3::new(0.0, 0.6 * d + 0.3 * w.min(h), m + 0.5 * h),
                    0.3 * w.min(h),
                    Look::flat([1.0, 0.93, 0.75]),
                );
            } else {
                let r = 0.5 * w.min(h);
                let rim = custom(f.color, pick(&[BLACK, wood(id, 17), METAL], id, 18));
                p.cylinder(Vec3::new(0.0, 0.0, m + 0.5 * h), Vec3::Y, r, r, d, rim, true);
                p.cylinder(
                    Vec3::new(0.0, d, m + 0.5 * h),
                    Vec3::Y,
                    0.9 * r,
                    0.9 * r,
                    0.002,
                    Look::new([0.95, 0.95, 0.93], [0.05, 0.05, 0.05], Tex::Clock, r),
                    false,
                );
            }
        }
        FixtureClass::SwitchBox => {
            let look = custom(f.color, WHITE_PLASTIC);
            p.cuboid(
                Vec3::new(0.0, 0.5 * d, m + 0.5 * h),
                Vec3::new(0.5 * w, 0.5 * d, 0.5 * h),
                look,
                true,
            );
            p.cuboid(
                Vec3::new(0.0, d + 0.005, m + 0.5 * h),
                Vec3::new(0.18 * w, 0.005, 0.28 * h),
                Look::flat([0.75, 0.75, 0.72]),
                false,
            );
        }
        FixtureClass::SafetyBox => {
            let look = custom(
                f.color,
                pick(
                    &[Look::new([0.75, 0.1, 0.08], [0.6, 0.08, 0.06], Tex::Metal, 0.05), METAL],
                    id,
                    19,
                ),
            );
            p.cuboid(
                Vec3::new(0.0, 0.5 * d, m + 0.5 * h),
                Vec3::new(0.5 * w, 0.5 * d, 0.5 * h),
                look,
                true,
            );
            p.cuboid(
                Vec3::new(0.0, d + 0.002, m + 0.72 * h),
                Vec3::new(0.3 * w, 0.002, 0.12 * h),
                Look::new([0.96, 0.96, 0.95], [0.8, 0.1, 0.1], Tex::Sign, 1.0),
                false,
            );
            p.cuboid(
                Vec3::new(0.38 * w, d + 0.015, m + 0.45 * h),
                Vec3::new(0.015, 0.015, 0.06 * h),
                DARK_METAL,
                true,
            );
        }
        FixtureClass::Pipe => {
            let r = 0.5 * w;
            let look = custom(f.color, Look::new([0.88, 0.88, 0.85], [0.8, 0.8, 0.78], Tex::Flat, 1.0));
            p.cylinder(Vec3::new(0.0, d - r, m), Vec3::Z, r, r, h, look, true);
            let mut z = m + 0.4;
            while z < m + h - 0.2 {
                p.cuboid(
                    Vec3::new(0.0, 0.5 * (d - r), z),
                    Vec3::new(0.6 * r, 0.5 * (d - r) + 0.005, 0.02),
                    METAL,
                    true,
                );
                p.cylinder(
                    Vec3::new(0.0, d - r, z - 0.03),
                    Vec3::Z,
                    1.12 * r,
                    1.12 * r,
                    0.06,
                    look,
                    false,
                );
                z += 0.8;
            }
        }
    }
}

/// Parts of a floor obstacle. Local frame: x along the obstacle's yaw, z up.
pub fn obstacle_parts(o: &Obstacle, out: &mut Vec<Part>) {
    let frame = Local {
        origin: o.position,
        x: Vec2::from_angle(o.yaw_rad),
        y: Vec2::from_angle(o.yaw_rad).perp(),
    };
    let mut p = PartList {
        out,
        frame,
        instance: o.instance,
    };
    let (w, d, h) = (o.size_m.x, o.size_m.y, o.size_m.z);
    let id = o.instance;
    match o.class {
        ObstacleClass::Chair => {
            let seat_z = (0.53 * h).min(0.5);
            let leg = 0.02f32.max(0.05 * w.min(d));
            let fabric = custom(
                o.color,
                pick(
                    &[
                        Look::new([0.15, 0.2, 0.45], [0.2, 0.25, 0.5], Tex::Carpet, 0.02),
                        Look::new([0.1, 0.1, 0.1], [0.16, 0.16, 0.16], Tex::Carpet, 0.02),
                        Look::new([0.55, 0.12, 0.1], [0.6, 0.18, 0.15], Tex::Carpet, 0.02),
                        wood(id, 20),
                    ],
                    id,
                    21,
                ),
            );
            let legs = pick(&[METAL, DARK_METAL, wood(id, 22)], id, 23);
            for (sx, sy) in [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)] {
                p.cuboid(
                    Vec3::new(sx * (0.5 * w - leg), sy * (0.5 * d - leg), 0.5 * seat_z),
                    Vec3::new(0.5 * leg, 0.5 * leg, 0.5 * seat_z),
                    legs,
                    true,
                );
            }
            p.cuboid(
                Vec3::new(0.0, 0.0, seat_z + 0.025),
                Vec3::new(0.5 * w, 0.5 * d, 0.025),
                fabric,
                true,
            );
            let back_h = h - seat_z - 0.05;
            if back_h > 0.05 {
                p.cuboid(
                    Vec3::new(-0.5 * w + 0.025, 0.0, seat_z + 0.05 + 0.5 * back_h),
                    Vec3::new(0.025, 0.5 * d, 0.5 * back_h),
                    fabric,
                    true,
                );
            }
        }
        ObstacleClass::Rack | ObstacleClass::ShoeRack => {
            let shoe = o.class == ObstacleClass::ShoeRack;
            let look = custom(
                o.color,
                if shoe {
                    pick(&[wood(id, 24), WHITE_PLASTIC, METAL], id, 25)
                } else {
                    wood(id, 26)
                },
            );
            let t = 0.025f32;
            p.cuboid(
                Vec3::new(-0.5 * w + 0.5 * t, 0.0, 0.5 * h),
                Vec3::new(0.5 * t, 0.5 * d, 0.5 * h),
                look,
                true,
            );
            p.cuboid(
                Vec3::new(0.5 * w - 0.5 * t, 0.0, 0.5 * h),
                Vec3::new(0.5 * t, 0.5 * d, 0.5 * h),
                look,
                true,
            );
            p.cuboid(
                Vec3::new(0.0, 0.5 * d - 0.005, 0.5 * h),
                Vec3::new(0.5 * w, 0.005, 0.5 * h),
                look,
                true,
            );
            // A kick plate closes the front below the bottom shelf.
            let plinth = 0.08f32.min(0.2 * h);
            p.cuboid(
                Vec3::new(0.0, -0.5 * d + 0.01, 0.5 * plinth),
                Vec3::new(0.5 * w - t, 0.01, 0.5 * plinth),
                look,
                true,
            );
            let shelves = if shoe { 3 } else { 5 };
            for k in 0..shelves {
                let z = if k == 0 {
                    plinth + 0.5 * t
                } else {
                    plinth + (h - plinth) * k as f32 / (shelves - 1) as f32 - 0.5 * t
                };
                p.cuboid(
                    Vec3::new(0.0, 0.0, z),
                    Vec3::new(0.5 * w - t, 0.5 * d, 0.5 * t),
                    look,
                    true,
                );
                if k + 1 == shelves {
                    break;
                }
                // Things on the shelf.
                let gap = (h - plinth) / (shelves - 1) as f32;
                let n = 2 + (hash01(id, 30 + k) * 3.0) as u32;
                for j in 0..n {
                    let salt = 40 + 10 * k + j;
                    let iw = (w - 2.0 * t) / n as f32;
                    let x = -0.5 * w + t + iw * (j as f32 + 0.5);
                    let ih = gap * (0.3 + 0.5 * hash01(id, salt));
                    let color = if shoe {
                        pick(
                            &[
                                [0.08, 0.06, 0.05],
                                [0.35, 0.2, 0.1],
                                [0.85, 0.85, 0.85],
                                [0.6, 0.1, 0.1],
                            ],
                            id,
                            salt + 1,
                        )
                    } else {
                        pick(&ITEM_COLORS, id, salt + 2)
                    };
                    let ih = if shoe { 0.1f32.min(ih) } else { ih };
                    p.cuboid(
                        Vec3::new(x, -0.05 * d, z + 0.5 * t + 0.5 * ih),
                        Vec3::new(0.4 * iw, 0.35 * d, 0.5 * ih),
                        Look::new(color, color.map(|c| c * 0.7), Tex::Cardboard, 0.2),
                        false,
                    );
                }
            }
        }
        ObstacleClass::Dustbin => {
            let r = 0.5 * w;
            let look = custom(
                o.color,
                pick(
                    &[
                        Look::new([0.2, 0.22, 0.25], [0.15, 0.16, 0.18], Tex::Metal, 0.05),
                        Look::new([0.1, 0.35, 0.6], [0.08, 0.28, 0.5], Tex::Flat, 1.0),
                        Look::new([0.15, 0.45, 0.2], [0.1, 0.35, 0.15], Tex::Flat, 1.0),
                        METAL,
                    ],
                    id,
                    27,
                ),
            );
            p.cylinder(Vec3::ZERO, Vec3::Z, 0.85 * r, r, h, look, true);
            p.cylinder(
                Vec3::new(0.0, 0.0, h - 0.03),
                Vec3::Z,
                1.04 * r,
                1.04 * r,
                0.03,
                look,
                false,
            );
            p.cylinder(
                Vec3::new(0.0, 0.0, h - 0.06),
                Vec3::Z,
                0.97 * r,
                0.97 * r,
                0.04,
                BLACK,
                false,
            );
        }
        ObstacleClass::PlantPot => {
            let r = 0.5 * w;
            let pot_h = 0.38 * h;
            let pot = custom(
                o.color,
                pick(
                    &[
                        Look::new([0.7, 0.35, 0.2], [0.6, 0.3, 0.17], Tex::Concrete, 0.1),
                        Look::flat([0.9, 0.9, 0.88]),
                        Look::flat([0.15, 0.15, 0.16]),
                    ],
                    id,
                    28,
                ),
            );
            p.cylinder(Vec3::ZERO, Vec3::Z, 0.75 * r, r, pot_h, pot, true);
            p.cylinder(
                Vec3::new(0.0, 0.0, pot_h),
                Vec3::Z,
                0.3 * r,
                0.3 * r,
                0.15 * h,
                Look::flat([0.35, 0.25, 0.12]),
                true,
            );
            let leaves = Look::new([0.15, 0.45, 0.12], [0.3, 0.6, 0.2], Tex::Foliage, 0.05);
            let n = 4 + (hash01(id, 29) * 3.0) as u32;
            for k in 0..n {
                let a = k as f32 / n as f32 * std::f32::consts::TAU + hash01(id, 60 + k);
                let rr = 0.45 * r * hash01(id, 70 + k);
                let z = pot_h + (0.25 + 0.5 * hash01(id, 80 + k)) * (h - pot_h);
                let s = (0.35 + 0.2 * hash01(id, 90 + k)) * r.max(0.5 * (h - pot_h) * 0.5);
                p.sphere(Vec3::new(rr * a.cos(), rr * a.sin(), z.min(h - s)), s.min(r), leaves);
            }
            // A solid core for the foliage.
            p.cylinder(
                Vec3::new(0.0, 0.0, pot_h),
                Vec3::Z,
                0.6 * r,
                0.6 * r,
                h - pot_h,
                leaves,
                true,
            );
        }
        ObstacleClass::Box => {
            let look = custom(
                o.color,
                Look::new([0.66, 0.5, 0.32], [0.75, 0.68, 0.55], Tex::Cardboard, 0.3),
            );
            p.cuboid(
                Vec3::new(0.0, 0.0, 0.5 * h),
                Vec3::new(0.5 * w, 0.5 * d, 0.5 * h),
                look,
                true,
            );
        }
    }
}

/// All fixture and obstacle parts of a world.
pub fn world_parts(world: &World) -> Vec<Part> {
    let mut out = Vec::new();
    for f in &world.fixtures {
        fixture_parts(f, &mut out);
    }
    for o in &world.obstacles {
        obstacle_parts(o, &mut out);
    }
    out
}
