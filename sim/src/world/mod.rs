//! World description: the indoor scene a robot runs in.
//!
//! Loading is two-stage: [`raw`] holds the serde structures exactly as a
//! person writes them (unknown keys rejected), then [`World::from_str`]
//! checks every value and builds the validated [`World`], in which every
//! object has a semantic class and an instance id. Every error names the
//! file, the field and the reason.

pub mod class;
pub mod geom2;
pub mod material;
pub mod raw;

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use glam::{Vec2, Vec3};
use navigator::perception::LitterClass;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

pub use class::{FixtureClass, ObstacleClass, SemanticClass};
use geom2::{Footprint, OrientedRect};
pub use material::{Material, TextureKind};
use raw::{Face, RawWorld};

/// Instance id as written to instance maps; `0` is "nothing".
pub type InstanceId = u32;

const DEFAULT_WALL_HEIGHT_M: f32 = 2.5;
/// Limits on what a world file may ask for, far beyond any building a
/// cleaning robot works in: the span of one room, the distance of any point
/// from the origin, a wall's height, a polygon's vertices, litter items.
pub const MAX_EXTENT_M: f32 = 100.0;
pub const MAX_COORD_M: f32 = 200.0;
pub const MAX_HEIGHT_M: f32 = 10.0;
pub const MAX_POLYGON_VERTICES: usize = 256;
pub const MAX_LITTER: u32 = 500;
/// Thickness of walls that do not give one.
pub(crate) const DEFAULT_WALL_THICKNESS_M: f32 = 0.1;
const DEFAULT_WALL_MATERIAL: &str = "paint_white";
const DEFAULT_FLOOR_MATERIAL: &str = "tiles_grey";
const DEFAULT_CEILING_MATERIAL: &str = "ceiling_white";
const DEFAULT_AMBIENT: f32 = 0.35;

/// What went wrong loading a world (or any other file the simulator reads).
#[derive(Debug, thiserror::Error)]
pub enum LoadError {
    /// The cause is part of the message (and not a separate `source`, which
    /// error reporters would print a second time).
    #[error("{file}: cannot read: {cause}")]
    Io { file: PathBuf, cause: std::io::Error },
    #[error("{file}: {field}: {reason}")]
    Invalid {
        file: PathBuf,
        /// Dotted path of the offending key, e.g. `fixtures[2].along_m`.
        field: String,
        reason: String,
    },
}

impl LoadError {
    pub fn invalid(file: &Path, field: impl Into<String>, reason: impl Into<String>) -> Self {
        LoadError::Invalid {
            file: file.to_path_buf(),
            field: field.into(),
            reason: reason.into(),
        }
    }

    pub fn field(&self) -> Option<&str> {
        match self {
            LoadError::Invalid { field, .. } => Some(field),
            LoadError::Io { .. } => None,
        }
    }
}

/// Parses TOML into `T`, turning serde's complaints into a [`LoadError`] that
/// names the key path and the line. A NaN or infinite number anywhere in the
/// document is refused first, naming its key: no setting of this project
/// takes one.
pub fn parse_toml<T: serde::de::DeserializeOwned>(file: &Path, text: &str) -> Result<T, LoadError> {
    let syntax = |e: &dyn std::fmt::Display| {
        LoadError::invalid(
            file,
            "(document)",
            format!("TOML syntax error: {}", excerpt(&one_line(&e.to_string()))),
        )
    };
    let table: toml::Table = toml::from_str(text).map_err(|e| syntax(&e))?;
    if let Some(key) = non_finite_key(&toml::Value::Table(table), String::new()) {
        return Err(LoadError::invalid(
            file,
            key,
            "must be a finite number (nan and inf are not accepted)".to_string(),
        ));
    }
    let de = toml::Deserializer::parse(text).map_err(|e| syntax(&e))?;
    serde_path_to_error::deserialize(de).map_err(|e| {
        let path = e.path().to_string();
        let field = if path.is_empty() || path == "." {
            "(document)".to_string()
        } else {
            path
        };
        let inner = e.into_inner();
        let location = inner
            .span()
            .map(|s| {
                let line = text[..s.start.min(text.len())].matches('\n').count() + 1;
                format!(" (line {line})")
            })
            .unwrap_or_default();
        LoadError::invalid(file, field, format!("{}{location}", excerpt(inner.message().trim())))
    })
}

/// The key path (`a.b[2].c`) of the first NaN or infinite float in `value`.
fn non_finite_key(value: &toml::Value, path: String) -> Option<String> {
    match value {
        toml::Value::Float(f) if !f.is_finite() => Some(path),
        toml::Value::Table(t) => t.iter().find_map(|(k, v)| {
            let p = if path.is_empty() {
                k.clone()
            } else {
                format!("{path}.{k}")
            };
            non_finite_key(v, p)
        }),
        toml::Value::Array(a) => a
            .iter()
            .enumerate()
            .find_map(|(i, v)| non_finite_key(v, format!("{path}[{i}]"))),
        _ => None,
    }
}

/// At most a few hundred characters of a message that may quote the input.
fn excerpt(s: &str) -> String {
    const MAX_CHARS: usize = 300;
    if s.chars().count() <= MAX_CHARS {
        s.to_string()
    } else {
        let head: String = s.chars().take(MAX_CHARS).collect();
        format!("{head}... (cut)")
    }
}

fn one_line(s: &str) -> String {
    s.split_whitespace().collect::<Vec<_>>().join(" ")
}

/// Metadata of one instance id.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct InstanceInfo {
    pub id: InstanceId,
    pub class: SemanticClass,
    pub name: String,
}

#[derive(Clone, Debug, PartialEq)]
pub struct Floor {
    pub name: String,
    pub polygon: Vec<Vec2>,
    pub material: usize,
    pub instance: InstanceId,
}

#[derive(Clone, Debug, PartialEq)]
pub struct Ceiling {
    pub height_m: f32,
    pub material: usize,
    pub instance: InstanceId,
}

/// A straight wall. Geometry is the centre line `start`-`end`; `solid` lists
/// the intervals along it (from `start`) where the wall exists, so doorways
/// are gaps.
#[derive(Clone, Debug, PartialEq)]
pub struct Wall {
    pub name: String,
    pub start: Vec2,
    pub end: Vec2,
    pub thickness_m: f32,
    pub height_m: f32,
    pub material: usize,
    pub instance: InstanceId,
    pub solid: Vec<(f32, f32)>,
}

impl Wall {
    pub fn length_m(&self) -> f32 {
        self.start.distance(self.end)
    }

    pub fn direction(&self) -> Vec2 {
        (self.end - self.start).normalize_or_zero()
    }

    /// Footprints of the solid pieces.
    pub fn piece_rects(&self) -> impl Iterator<Item = OrientedRect> + '_ {
        let d = self.direction();
        let yaw = d.y.atan2(d.x);
        self.solid.iter().map(move |&(a, b)| {
            OrientedRect::new(
                self.start + d * (0.5 * (a + b)),
                yaw,
                Vec2::new(0.5 * (b - a), 0.5 * self.thickness_m),
            )
        })
    }
}

/// Something mounted on a wall face.
#[derive(Clone, Debug, PartialEq)]
pub struct Fixture {
    pub class: FixtureClass,
    pub name: String,
    pub wall: usize,
    /// Centre of the fixture's back, on the wall face, on the floor plane.
    pub face_center: Vec2,
    /// Unit vector along the wall.
    pub along_dir: Vec2,
    /// Unit vector out of the wall face, into the space the fixture faces.
    pub normal: Vec2,
    pub mount_height_m: f32,
    pub width_m: f32,
    pub height_m: f32,
    pub protrusion_m: f32,
    pub variant: Option<String>,
    pub color: Option<[f32; 3]>,
    pub instance: InstanceId,
}

impl Fixture {
    /// Floor footprint of the part standing out of the wall.
    pub fn footprint(&self) -> OrientedRect {
        OrientedRect::new(
            self.face_center + self.normal * (0.5 * self.protrusion_m),
            self.along_dir.y.atan2(self.along_dir.x),
            Vec2::new(0.5 * self.width_m, 0.5 * self.protrusion_m),
        )
    }

    pub fn top_m(&self) -> f32 {
        self.mount_height_m + self.height_m
    }
}

#[derive(Clone, Debug, PartialEq)]
pub struct Obstacle {
    pub class: ObstacleClass,
    pub name: String,
    pub position: Vec2,
    pub yaw_rad: f32,
    /// `[width, depth, height]`.
    pub size_m: Vec3,
    pub color: Option<[f32; 3]>,
    pub instance: InstanceId,
}

impl Obstacle {
    pub fn footprint(&self) -> Footprint {
        if self.class.is_round() {
            Footprint::Circle {
                center: self.position,
                radius: 0.5 * self.size_m.x,
            }
        } else {
            Footprint::Rect(OrientedRect::new(
                self.position,
                self.yaw_rad,
                Vec2::new(0.5 * self.size_m.x, 0.5 * self.size_m.y),
            ))
        }
    }
}

#[derive(Clone, Debug, PartialEq)]
pub struct Litter {
    pub class: LitterClass,
    pub position: Vec2,
    pub yaw_rad: f32,
    /// Footprint diameter.
    pub size_m: f32,
    pub instance: InstanceId,
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Light {
    pub position: Vec3,
    pub intensity: f32,
    pub color: [f32; 3],
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Spawn {
    pub name: String,
    pub x_m: f32,
    pub y_m: f32,
    pub yaw_rad: f32,
}

/// A validated world.
#[derive(Clone, Debug)]
pub struct World {
    pub name: String,
    pub source: PathBuf,
    pub ambient: f32,
    pub ceiling: Option<Ceiling>,
    pub materials: Vec<Material>,
    pub floors: Vec<Floor>,
    pub walls: Vec<Wall>,
    pub fixtures: Vec<Fixture>,
    pub obstacles: Vec<Obstacle>,
    pub litter: Vec<Litter>,
    pub lights: Vec<Light>,
    pub spawns: Vec<Spawn>,
    /// Indexed by instance id; entry 0 is the void.
    pub instances: Vec<InstanceInfo>,
}

impl World {
    /// Reads and validates a world file. `seed` drives litter scatters that
    /// do not fix their own seed.
    pub fn from_file(path: &Path, seed: u64) -> Result<World, LoadError> {
        let text = crate::assets::read_source(path).map_err(|cause| LoadError::Io {
            file: path.to_path_buf(),
            cause,
        })?;
        World::from_str(&text, path, seed)
    }

    /// Validates world text; `file` is used in messages.
    pub fn from_str(text: &str, file: &Path, seed: u64) -> Result<World, LoadError> {
        let raw: RawWorld = parse_toml(file, text)?;
        Builder::new(file, seed).build(raw)
    }

    pub fn spawn(&self, name: &str) -> Option<&Spawn> {
        self.spawns.iter().find(|s| s.name == name)
    }

    pub fn instance(&self, id: InstanceId) -> Option<&InstanceInfo> {
        self.instances.get(id as usize)
    }

    /// Class of every instance id (index = id), for turning instance maps into semantic maps.
    pub fn class_table(&self) -> Vec<SemanticClass> {
        self.instances.iter().map(|i| i.class).collect()
    }

    pub fn wall_index(&self, name: &str) -> Option<usize> {
        self.walls.iter().position(|w| w.name == name)
    }

    /// Footprints the robot cannot drive through: wall pieces, obstacles and
    /// fixtures reaching down to the floor.
    pub fn blocking_footprints(&self) -> Vec<Footprint> {
        let mut out: Vec<Footprint> = self
            .walls
            .iter()
            .flat_map(|w| w.piece_rects().map(Footprint::Rect))
            .collect();
        out.extend(self.obstacles.iter().map(Obstacle::footprint));
        out.extend(
            self.fixtures
                .iter()
                .filter(|f| f.mount_height_m < 0.05 && f.protrusion_m > 0.0)
                .map(|f| Footprint::Rect(f.footprint())),
        );
        out
    }

    /// Whether a point lies on some floor region.
    pub fn on_floor(&self, p: Vec2) -> bool {
        self.floors.iter().any(|f| geom2::point_in_polygon(p, &f.polygon))
    }

    /// The solid outline nearest to `p` (walls, floor obstacles, fixtures
    /// standing on the floor), named, with its signed distance (negative
    /// inside).
    pub fn nearest_solid(&self, p: Vec2) -> Option<(String, f32)> {
        let walls = self.walls.iter().flat_map(|w| {
            w.piece_rects()
                .map(move |r| (format!("wall `{}`", w.name), Footprint::Rect(r).signed_distance(p)))
        });
        let obstacles = self
            .obstacles
            .iter()
            .map(|o| (format!("obstacle `{}`", o.name), o.footprint().signed_distance(p)));
        let fixtures = self
            .fixtures
            .iter()
            .filter(|x| x.mount_height_m < 0.05 && x.protrusion_m > 0.0)
            .map(|x| {
                (
                    format!("fixture `{}`", x.name),
                    Footprint::Rect(x.footprint()).signed_distance(p),
                )
            });
        walls
            .chain(obstacles)
            .chain(fixtures)
            .min_by(|a, b| a.1.total_cmp(&b.1))
    }

    /// Axis-aligned bounds `(min, max)` of all floors and walls.
    pub fn bounds(&self) -> (Vec2, Vec2) {
        let mut lo = Vec2::splat(f32::INFINITY);
        let mut hi = Vec2::splat(f32::NEG_INFINITY);
        for p in self.floors.iter().flat_map(|f| f.polygon.iter().copied()) {
            lo = lo.min(p);
            hi = hi.max(p);
        }
        for w in &self.walls {
            for r in w.piece_rects() {
                for c in r.corners() {
                    lo = lo.min(c);
                    hi = hi.max(c);
                }
            }
        }
        if !lo.is_finite() {
            return (Vec2::ZERO, Vec2::ONE);
        }
        (lo, hi)
    }

    pub fn material(&self, name: &str) -> Option<usize> {
        self.materials.iter().position(|m| m.name == name)
    }
}

/// Interpretation of one raw wall before fixtures are placed.
struct WallFrame {
    dir: Vec2,
    /// Offset of `along = 0` from the centre-line start.
    along_offset_m: f32,
    /// Usable length for fixtures.
    face_length_m: f32,
    /// Sign of the default face (+1 left of `dir`), `None` when a face must be named.
    default_face: Option<f32>,
    gaps: Vec<(f32, f32)>,
}

struct Builder<'a> {
    file: &'a Path,
    seed: u64,
    instances: Vec<InstanceInfo>,
}

fn v2(a: [f32; 2]) -> Vec2 {
    Vec2::new(a[0], a[1])
}

impl<'a> Builder<'a> {
    fn new(file: &'a Path, seed: u64) -> Self {
        Self {
            file,
            seed,
            instances: vec![InstanceInfo {
                id: 0,
                class: SemanticClass::Void,
                name: "void".into(),
            }],
        }
    }

    fn err(&self, field: impl Into<String>, reason: impl Into<String>) -> LoadError {
        LoadError::invalid(self.file, field, reason)
    }

    fn new_instance(&mut self, class: SemanticClass, name: String) -> InstanceId {
        let id = self.instances.len() as InstanceId;
        self.instances.push(InstanceInfo { id, class, name });
        id
    }

    fn positive(&self, field: &str, v: f32) -> Result<f32, LoadError> {
        if !v.is_finite() || v <= 0.0 || v > MAX_EXTENT_M {
            return Err(self.err(
                field,
                format!("must be a positive number of metres, at most {MAX_EXTENT_M}, got {v}"),
            ));
        }
        Ok(v)
    }

    fn non_negative(&self, field: &str, v: f32) -> Result<f32, LoadError> {
        if !v.is_finite() || !(0.0..=MAX_EXTENT_M).contains(&v) {
            return Err(self.err(field, format!("must lie in 0..={MAX_EXTENT_M}, got {v}")));
        }
        Ok(v)
    }

    fn finite2(&self, field: &str, v: [f32; 2]) -> Result<Vec2, LoadError> {
        if !v.iter().all(|x| x.is_finite() && x.abs() <= MAX_COORD_M) {
            return Err(self.err(
                field,
                format!("must be finite and within {MAX_COORD_M} m of the origin, got {v:?}"),
            ));
        }
        Ok(v2(v))
    }

    fn height(&self, field: &str, v: f32) -> Result<f32, LoadError> {
        if !v.is_finite() || v <= 0.0 || v > MAX_HEIGHT_M {
            return Err(self.err(field, format!("must be a height in (0, {MAX_HEIGHT_M}] m, got {v}")));
        }
        Ok(v)
    }

    fn color(&self, field: &str, c: [f32; 3]) -> Result<[f32; 3], LoadError> {
        if !c.iter().all(|x| x.is_finite() && (0.0..=1.0).contains(x)) {
            return Err(self.err(field, format!("colour components must lie in 0..1, got {c:?}")));
        }
        Ok(c)
    }

    fn polygon(&self, field: &str, pts: &[[f32; 2]]) -> Result<Vec<Vec2>, LoadError> {
        if pts.len() < 3 || pts.len() > MAX_POLYGON_VERTICES {
            return Err(self.err(
                field,
                format!(
                    "a polygon needs 3 to {MAX_POLYGON_VERTICES} vertices, got {}",
                    pts.len()
                ),
            ));
        }
        let poly: Vec<Vec2> = pts.iter().map(|p| v2(*p)).collect();
        if !poly
            .iter()
            .all(|p| p.is_finite() && p.abs().max_element() <= MAX_COORD_M)
        {
            return Err(self.err(
                field,
                format!("vertices must be finite and within {MAX_COORD_M} m of the origin"),
            ));
        }
        let (lo, hi) = poly
            .iter()
            .fold((poly[0], poly[0]), |(lo, hi), p| (lo.min(*p), hi.max(*p)));
        if (hi - lo).max_element() > MAX_EXTENT_M {
            return Err(self.err(
                field,
                format!(
                    "spans {:.0} m; a world's rooms span at most {MAX_EXTENT_M} m",
                    (hi - lo).max_element()
                ),
            ));
        }
        if let Some((i, j)) = geom2::first_crossing(&poly) {
            return Err(self.err(
                field,
                format!("edges {i} and {j} cross: the outline must not intersect itself"),
            ));
        }
        if geom2::signed_area2(&poly).abs() < 1e-4 {
            return Err(self.err(field, "polygon has no area"));
        }
        for i in 0..poly.len() {
            if poly[i].distance(poly[(i + 1) % poly.len()]) < 1e-3 {
                return Err(self.err(format!("{field}[{i}]"), "repeats the next vertex"));
            }
        }
        Ok(poly)
    }

    fn build(mut self, raw: RawWorld) -> Result<World, LoadError> {
        // Materials: built-ins, then the file's own.
        let mut materials = material::builtin_materials();
        for (i, m) in raw.materials.iter().enumerate() {
            let f = format!("materials[{i}]");
            if m.name.trim().is_empty() {
                return Err(self.err(format!("{f}.name"), "must not be empty"));
            }
            if materials.iter().any(|x| x.name == m.name) {
                return Err(self.err(format!("{f}.name"), format!("material `{}` is already defined", m.name)));
            }
            let color = self.color(&format!("{f}.color"), m.color)?;
            let color2 = match m.color2 {
                Some(c) => self.color(&format!("{f}.color2"), c)?,
                None => color.map(|x| x * 0.8),
            };
            let scale = match m.scale_m {
                Some(s) => self.positive(&format!("{f}.scale_m"), s)?,
                None => 0.5,
            };
            materials.push(Material::new(&m.name, color, color2, m.texture, scale));
        }
        let find_material = |field: &str, name: Option<&str>, default: &str| -> Result<usize, LoadError> {
            let name = name.unwrap_or(default);
            materials.iter().position(|m| m.name == name).ok_or_else(|| {
                let known: Vec<&str> = materials.iter().map(|m| m.name.as_str()).collect();
                LoadError::invalid(
                    self.file,
                    field,
                    format!("unknown material `{name}`; known: {}", known.join(", ")),
                )
            })
        };

        let ambient = raw.ambient.unwrap_or(DEFAULT_AMBIENT);
        if !(0.0..=1.0).contains(&ambient) {
            return Err(self.err("ambient", format!("must lie in 0..1, got {ambient}")));
        }

        // Floors and walls.
        let mut floors = Vec::new();
        let mut walls: Vec<Wall> = Vec::new();
        let mut frames: Vec<WallFrame> = Vec::new();
        let mut names: HashMap<String, String> = HashMap::new();
        for (ri, room) in raw.rooms.iter().enumerate() {
            let f = format!("rooms[{ri}]");
            if room.name.trim().is_empty() || room.name.contains('.') {
                return Err(self.err(format!("{f}.name"), "must be non-empty and contain no `.`"));
            }
            let poly = self.polygon(&format!("{f}.polygon"), &room.polygon)?;
            let height = self.height(
                &format!("{f}.wall_height_m"),
                room.wall_height_m.unwrap_or(DEFAULT_WALL_HEIGHT_M),
            )?;
            let thick = self.positive(
                &format!("{f}.wall_thickness_m"),
                room.wall_thickness_m.unwrap_or(DEFAULT_WALL_THICKNESS_M),
            )?;
            let wall_mat = find_material(
                &format!("{f}.wall_material"),
                room.wall_material.as_deref(),
                DEFAULT_WALL_MATERIAL,
            )?;
            let floor_mat = find_material(
                &format!("{f}.floor_material"),
                room.floor_material.as_deref(),
                DEFAULT_FLOOR_MATERIAL,
            )?;
            let ccw = geom2::signed_area2(&poly) > 0.0;
            // Interior is on the left of each edge for CCW outlines.
            let inside_sign = if ccw { 1.0 } else { -1.0 };
            let n = poly.len();
            let mut gaps_per_edge: Vec<Vec<(f32, f32)>> = vec![Vec::new(); n];
            for (oi, o) in room.openings.iter().enumerate() {
                let of = format!("{f}.openings[{oi}]");
                if o.edge >= n {
                    return Err(self.err(
                        format!("{of}.edge"),
                        format!("room has edges 0..{}, got {}", n - 1, o.edge),
                    ));
                }
                let len = poly[o.edge].distance(poly[(o.edge + 1) % n]);
                if !(o.from_m.is_finite() && o.to_m.is_finite())
                    || o.from_m < 0.0
                    || o.to_m > len + 1e-4
                    || o.to_m <= o.from_m
                {
                    return Err(self.err(
                        format!("{of}.from_m"),
                        format!(
                            "opening must satisfy 0 <= from_m < to_m <= {len:.3} (edge length), got {}..{}",
                            o.from_m, o.to_m
                        ),
                    ));
                }
                gaps_per_edge[o.edge].push((o.from_m, o.to_m));
            }
            if room.floor.unwrap_or(true) {
                let floor_instance = self.new_instance(SemanticClass::Floor, format!("{}.floor", room.name));
                floors.push(Floor {
                    name: room.name.clone(),
                    polygon: poly.clone(),
                    material: floor_mat,
                    instance: floor_instance,
                });
            }
            for e in 0..n {
                let (a, b) = (poly[e], poly[(e + 1) % n]);
                let dir = (b - a).normalize();
                let outward = -dir.perp() * inside_sign;
                let len = a.distance(b);
                let start = a + outward * (0.5 * thick) - dir * thick;
                let end = b + outward * (0.5 * thick) + dir * thick;
                let mut gaps = gaps_per_edge[e].clone();
                gaps.sort_by(|x, y| x.0.total_cmp(&y.0));
                for w in gaps.windows(2) {
                    if w[1].0 < w[0].1 {
                        return Err(self.err(format!("{f}.openings"), format!("openings on edge {e} overlap")));
                    }
                }
                // Solid intervals in centre-line coordinates (face origin sits at `thick`).
                let mut solid = Vec::new();
                let mut cursor = 0.0;
                for &(g0, g1) in &gaps {
                    let (s0, s1) = (g0 + thick, g1 + thick);
                    if s0 > cursor + 1e-4 {
                        solid.push((cursor, s0));
                    }
                    cursor = s1;
                }
                let total = len + 2.0 * thick;
                if total > cursor + 1e-4 {
                    solid.push((cursor, total));
                }
                let name = format!("{}.{e}", room.name);
                let instance = self.new_instance(SemanticClass::Wall, name.clone());
                walls.push(Wall {
                    name: name.clone(),
                    start,
                    end,
                    thickness_m: thick,
                    height_m: height,
                    material: wall_mat,
                    instance,
                    solid,
                });
                frames.push(WallFrame {
                    dir,
                    along_offset_m: thick,
                    face_length_m: len,
                    default_face: Some(inside_sign),
                    gaps,
                });
                names.insert(name, f.clone());
            }
        }
        for (fi, fl) in raw.floors.iter().enumerate() {
            let f = format!("floors[{fi}]");
            let poly = self.polygon(&format!("{f}.polygon"), &fl.polygon)?;
            let mat = find_material(&format!("{f}.material"), fl.material.as_deref(), DEFAULT_FLOOR_MATERIAL)?;
            let name = fl.name.clone().unwrap_or_else(|| format!("floor{fi}"));
            let instance = self.new_instance(SemanticClass::Floor, name.clone());
            floors.push(Floor {
                name,
                polygon: poly,
                material: mat,
                instance,
            });
        }
        if floors.is_empty() {
            return Err(self.err("rooms", "a world needs at least one room or floor polygon"));
        }
        for (wi, w) in raw.walls.iter().enumerate() {
            let f = format!("walls[{wi}]");
            if w.name.trim().is_empty() {
                return Err(self.err(format!("{f}.name"), "must not be empty"));
            }
            if let Some(prev) = names.get(&w.name) {
                return Err(self.err(
                    format!("{f}.name"),
                    format!("wall name `{}` is already used by {prev}", w.name),
                ));
            }
            let a = self.finite2(&format!("{f}.from"), w.from)?;
            let b = self.finite2(&format!("{f}.to"), w.to)?;
            let len = a.distance(b);
            if len < 0.01 {
                return Err(self.err(format!("{f}.to"), "wall is shorter than 1 cm"));
            }
            let height = self.height(&format!("{f}.height_m"), w.height_m.unwrap_or(DEFAULT_WALL_HEIGHT_M))?;
            let thick = self.positive(
                &format!("{f}.thickness_m"),
                w.thickness_m.unwrap_or(DEFAULT_WALL_THICKNESS_M),
            )?;
            let mat = find_material(&format!("{f}.material"), w.material.as_deref(), DEFAULT_WALL_MATERIAL)?;
            let instance = self.new_instance(SemanticClass::Wall, w.name.clone());
            walls.push(Wall {
                name: w.name.clone(),
                start: a,
                end: b,
                thickness_m: thick,
                height_m: height,
                material: mat,
                instance,
                solid: vec![(0.0, len)],
            });
            frames.push(WallFrame {
                dir: (b - a) / len,
                along_offset_m: 0.0,
                face_length_m: len,
                default_face: None,
                gaps: Vec::new(),
            });
            names.insert(w.name.clone(), f);
        }

        let max_wall_height = walls.iter().map(|w| w.height_m).fold(0.0, f32::max);
        let ceiling = match raw.ceiling_height_m {
            Some(0.0) => None,
            Some(h) => {
                let h = self.positive("ceiling_height_m", h)?;
                let mat = find_material(
                    "ceiling_material",
                    raw.ceiling_material.as_deref(),
                    DEFAULT_CEILING_MATERIAL,
                )?;
                let instance = self.new_instance(SemanticClass::Ceiling, "ceiling".into());
                Some(Ceiling {
                    height_m: h,
                    material: mat,
                    instance,
                })
            }
            None if max_wall_height > 0.0 => {
                let mat = find_material(
                    "ceiling_material",
                    raw.ceiling_material.as_deref(),
                    DEFAULT_CEILING_MATERIAL,
                )?;
                let instance = self.new_instance(SemanticClass::Ceiling, "ceiling".into());
                Some(Ceiling {
                    height_m: max_wall_height,
                    material: mat,
                    instance,
                })
            }
            None => None,
        };

        // Fixtures.
        let mut fixtures = Vec::new();
        for (xi, x) in raw.fixtures.iter().enumerate() {
            let f = format!("fixtures[{xi}]");
            let Some(wall_idx) = walls.iter().position(|w| w.name == x.wall) else {
                let known: Vec<&str> = walls.iter().map(|w| w.name.as_str()).collect();
                return Err(self.err(
                    format!("{f}.wall"),
                    format!("no wall named `{}`; walls are: {}", x.wall, known.join(", ")),
                ));
            };
            let wall = &walls[wall_idx];
            let frame = &frames[wall_idx];
            let [dm, dw, dh, dp] = x.class.default_dimensions_m();
            let mount = self.non_negative(&format!("{f}.mount_height_m"), x.mount_height_m.unwrap_or(dm))?;
            let width = self.positive(&format!("{f}.width_m"), x.width_m.unwrap_or(dw))?;
            let height = self.positive(&format!("{f}.height_m"), x.height_m.unwrap_or(dh))?;
            let protrusion = self.non_negative(&format!("{f}.protrusion_m"), x.protrusion_m.unwrap_or(dp))?;
            if !x.along_m.is_finite() {
                return Err(self.err(format!("{f}.along_m"), "must be a finite number"));
            }
            let (lo, hi) = (x.along_m - 0.5 * width, x.along_m + 0.5 * width);
            if lo < -1e-4 || hi > frame.face_length_m + 1e-4 {
                return Err(self.err(
                    format!("{f}.along_m"),
                    format!(
                        "fixture is off its wall: it spans {lo:.3}..{hi:.3} m but wall `{}` runs 0..{:.3} m",
                        wall.name, frame.face_length_m
                    ),
                ));
            }
            if let Some(g) = frame.gaps.iter().find(|g| hi > g.0 && lo < g.1) {
                return Err(self.err(
                    format!("{f}.along_m"),
                    format!(
                        "fixture overlaps the opening {:.3}..{:.3} m of wall `{}`",
                        g.0, g.1, wall.name
                    ),
                ));
            }
            if mount + height > wall.height_m + 1e-4 {
                return Err(self.err(
                    format!("{f}.height_m"),
                    format!(
                        "fixture top at {:.3} m is above the {:.3} m wall",
                        mount + height,
                        wall.height_m
                    ),
                ));
            }
            let face_sign = match (x.face, frame.default_face) {
                (Some(Face::Left), _) => 1.0,
                (Some(Face::Right), _) => -1.0,
                (None, Some(s)) => s,
                (None, None) => {
                    return Err(self.err(
                        format!("{f}.face"),
                        "required for free-standing walls: `left` or `right`",
                    ));
                }
            };
            let normal = frame.dir.perp() * face_sign;
            // Face of the wall on the chosen side: the centre line plus half the thickness.
            let centre_line_point = wall.start + frame.dir * (frame.along_offset_m + x.along_m);
            let face_center = centre_line_point + normal * (0.5 * wall.thickness_m);
            let color = x.color.map(|c| self.color(&format!("{f}.color"), c)).transpose()?;
            let name = x
                .name
                .clone()
                .unwrap_or_else(|| format!("{}#{xi}", x.class.semantic().name()));
            let instance = self.new_instance(x.class.semantic(), name.clone());
            fixtures.push(Fixture {
                class: x.class,
                name,
                wall: wall_idx,
                face_center,
                along_dir: frame.dir,
                normal,
                mount_height_m: mount,
                width_m: width,
                height_m: height,
                protrusion_m: protrusion,
                variant: x.variant.clone(),
                color,
                instance,
            });
        }

        // Obstacles.
        let mut obstacles: Vec<Obstacle> = Vec::new();
        let floor_polys: Vec<&[Vec2]> = floors.iter().map(|f| f.polygon.as_slice()).collect();
        let on_floor = |p: Vec2| floor_polys.iter().any(|poly| geom2::point_in_polygon(p, poly));
        let wall_rects: Vec<(usize, OrientedRect)> = walls
            .iter()
            .enumerate()
            .flat_map(|(i, w)| w.piece_rects().map(move |r| (i, r)))
            .collect();
        for (oi, o) in raw.obstacles.iter().enumerate() {
            let f = format!("obstacles[{oi}]");
            let pos = self.finite2(&format!("{f}.position"), o.position)?;
            let size = o.size_m.unwrap_or(o.class.default_size_m());
            for (k, s) in size.iter().enumerate() {
                self.positive(&format!("{f}.size_m[{k}]"), *s)?;
            }
            if !on_floor(pos) {
                return Err(self.err(
                    format!("{f}.position"),
                    format!("({:.3}, {:.3}) is not on any floor", pos.x, pos.y),
                ));
            }
            let color = o.color.map(|c| self.color(&format!("{f}.color"), c)).transpose()?;
            let name = o
                .name
                .clone()
                .unwrap_or_else(|| format!("{}#{oi}", o.class.semantic().name()));
            let size_m = if o.class.is_round() {
                Vec3::new(size[0], size[0], size[2])
            } else {
                Vec3::from(size)
            };
            let candidate = Obstacle {
                class: o.class,
                name,
                position: pos,
                yaw_rad: o.yaw_rad,
                size_m,
                color,
                instance: 0,
            };
            if let Some((wi, _)) = wall_rects.iter().find(|(_, r)| r.signed_distance(pos) < 0.0) {
                return Err(self.err(
                    format!("{f}.position"),
                    format!("obstacle centre is inside wall `{}`", walls[*wi].name),
                ));
            }
            let instance = self.new_instance(o.class.semantic(), candidate.name.clone());
            obstacles.push(Obstacle { instance, ..candidate });
        }

        // Everything litter must keep clear of.
        let mut blockers: Vec<(String, Footprint)> = wall_rects
            .iter()
            .map(|(i, r)| (format!("wall `{}`", walls[*i].name), Footprint::Rect(*r)))
            .collect();
        blockers.extend(
            obstacles
                .iter()
                .map(|o| (format!("obstacle `{}`", o.name), o.footprint())),
        );
        blockers.extend(
            fixtures
                .iter()
                .filter(|x| x.mount_height_m < 0.05 && x.protrusion_m > 0.0)
                .map(|x| (format!("fixture `{}`", x.name), Footprint::Rect(x.footprint()))),
        );

        // Litter: explicit items, then scatters.
        let mut litter: Vec<Litter> = Vec::new();
        for (li, l) in raw.litter.iter().enumerate() {
            let f = format!("litter[{li}]");
            let pos = self.finite2(&format!("{f}.position"), l.position)?;
            let size = self.positive(
                &format!("{f}.size_m"),
                l.size_m.unwrap_or(class::litter_default_size_m(l.class)),
            )?;
            if size > 0.5 {
                return Err(self.err(
                    format!("{f}.size_m"),
                    format!("litter larger than 0.5 m ({size}) is an obstacle, not litter"),
                ));
            }
            if !on_floor(pos) {
                return Err(self.err(
                    format!("{f}.position"),
                    format!("({:.3}, {:.3}) is not on any floor", pos.x, pos.y),
                ));
            }
            if let Some((what, _)) = blockers.iter().find(|(_, fp)| fp.signed_distance(pos) < 0.5 * size) {
                return Err(self.err(
                    format!("{f}.position"),
                    format!("litter at ({:.3}, {:.3}) is inside {what}", pos.x, pos.y),
                ));
            }
            let instance = self.new_instance(class::litter_semantic(l.class), format!("{}#{li}", l.class.name()));
            litter.push(Litter {
                class: l.class,
                position: pos,
                yaw_rad: l.yaw_rad,
                size_m: size,
                instance,
            });
        }
        for (si, s) in raw.litter_scatter.iter().enumerate() {
            let f = format!("litter_scatter[{si}]");
            let lo = self.finite2(&format!("{f}.min"), s.min)?;
            let hi = self.finite2(&format!("{f}.max"), s.max)?;
            if hi.x <= lo.x || hi.y <= lo.y {
                return Err(self.err(format!("{f}.max"), "must be greater than `min` in both x and y"));
            }
            if s.count > MAX_LITTER {
                return Err(self.err(
                    format!("{f}.count"),
                    format!("at most {MAX_LITTER} items in a world, got {}", s.count),
                ));
            }
            let spacing = self.non_negative(&format!("{f}.min_spacing_m"), s.min_spacing_m.unwrap_or(0.15))?;
            let clearance = self.non_negative(&format!("{f}.clearance_m"), s.clearance_m.unwrap_or(0.05))?;
            let mix: Vec<(LitterClass, f32)> = if s.mix.is_empty() {
                LitterClass::ALL.iter().map(|c| (*c, 1.0)).collect()
            } else {
                s.mix.iter().map(|(c, w)| (*c, *w)).collect()
            };
            let sum: f32 = mix.iter().map(|(_, w)| w).sum();
            if mix.iter().any(|(_, w)| !w.is_finite() || *w < 0.0) || !(sum.is_finite() && sum > 0.0) {
                return Err(self.err(format!("{f}.mix"), "weights must be non-negative and not all zero"));
            }
            let total: f32 = mix.iter().map(|(_, w)| w).sum();
            let seed = s
                .seed
                .unwrap_or_else(|| self.seed.wrapping_mul(0x9E37_79B9_7F4A_7C15).wrapping_add(si as u64));
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let mut placed = 0;
            let mut attempts = 0u32;
            let max_attempts = 200u32.saturating_mul(s.count).saturating_add(2000);
            while placed < s.count {
                attempts += 1;
                if attempts > max_attempts {
                    return Err(self.err(
                        format!("{f}.count"),
                        format!("could place only {placed} of {} items clear of walls, obstacles and each other; enlarge the region or lower the count", s.count),
                    ));
                }
                let p = Vec2::new(rng.random_range(lo.x..hi.x), rng.random_range(lo.y..hi.y));
                let mut pick = rng.random_range(0.0..total);
                let mut cls = mix[0].0;
                for (c, w) in &mix {
                    if pick < *w {
                        cls = *c;
                        break;
                    }
                    pick -= w;
                }
                let yaw = rng.random_range(-std::f32::consts::PI..std::f32::consts::PI);
                let size = class::litter_default_size_m(cls) * rng.random_range(0.8..1.25);
                if !on_floor(p)
                    || blockers
                        .iter()
                        .any(|(_, fp)| fp.signed_distance(p) < 0.5 * size + clearance)
                    || litter
                        .iter()
                        .any(|l| l.position.distance(p) < spacing.max(0.5 * (l.size_m + size)))
                {
                    continue;
                }
                let instance = self.new_instance(class::litter_semantic(cls), format!("{}#s{si}.{placed}", cls.name()));
                litter.push(Litter {
                    class: cls,
                    position: p,
                    yaw_rad: yaw,
                    size_m: size,
                    instance,
                });
                placed += 1;
            }
        }

        // Lights.
        let mut lights = Vec::new();
        for (i, l) in raw.lights.iter().enumerate() {
            let f = format!("lights[{i}]");
            if !l.position.iter().all(|x| x.is_finite()) {
                return Err(self.err(format!("{f}.position"), "must be finite"));
            }
            let intensity = self.non_negative(&format!("{f}.intensity"), l.intensity)?;
            let color = self.color(&format!("{f}.color"), l.color.unwrap_or([1.0, 1.0, 1.0]))?;
            lights.push(Light {
                position: Vec3::from(l.position),
                intensity,
                color,
            });
        }

        // Spawns.
        let mut spawns: Vec<Spawn> = Vec::new();
        for (i, s) in raw.spawns.iter().enumerate() {
            let f = format!("spawns[{i}]");
            if spawns.iter().any(|x| x.name == s.name) {
                return Err(self.err(format!("{f}.name"), format!("spawn `{}` is defined twice", s.name)));
            }
            if !s.pose.iter().all(|x| x.is_finite()) {
                return Err(self.err(format!("{f}.pose"), "must be finite `[x, y, yaw_rad]`"));
            }
            let p = Vec2::new(s.pose[0], s.pose[1]);
            if !on_floor(p) {
                return Err(self.err(
                    format!("{f}.pose"),
                    format!("({:.3}, {:.3}) is not on any floor", p.x, p.y),
                ));
            }
            if let Some((what, _)) = blockers.iter().find(|(_, fp)| fp.signed_distance(p) < 0.0) {
                return Err(self.err(format!("{f}.pose"), format!("spawn point is inside {what}")));
            }
            spawns.push(Spawn {
                name: s.name.clone(),
                x_m: s.pose[0],
                y_m: s.pose[1],
                yaw_rad: s.pose[2],
            });
        }

        Ok(World {
            name: raw.name.unwrap_or_else(|| {
                self.file
                    .file_stem()
                    .map(|s| s.to_string_lossy().into_owned())
                    .unwrap_or_else(|| "world".into())
            }),
            source: self.file.to_path_buf(),
            ambient,
            ceiling,
            materials,
            floors,
            walls,
            fixtures,
            obstacles,
            litter,
            lights,
            spawns,
            instances: self.instances,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const ROOM: &str = r#"
name = "box"
[[rooms]]
name = "r"
polygon = [[0, 0], [4, 0], [4, 3], [0, 3]]
openings = [{ edge = 1, from_m = 1.0, to_m = 2.0 }]
[[fixtures]]
class = "door"
wall = "r.0"
along_m = 2.0
[[spawns]]
name = "start"
pose = [1.0, 1.0, 0.0]
"#;

    #[test]
    fn room_walls_face_inwards() {
        let w = World::from_str(ROOM, Path::new("t.toml"), 0).expect("valid");
        assert_eq!(w.walls.len(), 4);
        let door = &w.fixtures[0];
        // Edge 0 runs along y = 0; the inside is +y.
        assert!((door.normal - Vec2::Y).length() < 1e-6);
        assert!((door.face_center - Vec2::new(2.0, 0.0)).length() < 1e-5);
        // Edge 1 has a 1 m doorway: two solid pieces.
        assert_eq!(w.walls[1].solid.len(), 2);
        assert!(w.on_floor(Vec2::new(2.0, 1.5)));
        assert!(w.spawn("start").is_some());
    }

    #[test]
    fn unknown_key_is_an_error_with_its_path() {
        let text = ROOM.replace("along_m = 2.0", "along_m = 2.0\ncolour = [1, 0, 0]");
        let e = World::from_str(&text, Path::new("t.toml"), 0).expect_err("unknown key");
        let msg = e.to_string();
        assert!(msg.contains("t.toml") && msg.contains("colour"), "{msg}");
    }
}
