//! Raw world-file structures, exactly as written in TOML. Every table denies
//! unknown keys; checking values is the job of `validate`.

use std::collections::BTreeMap;

use navigator::perception::LitterClass;
use serde::Deserialize;

use super::class::{FixtureClass, ObstacleClass};
use super::material::TextureKind;

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawWorld {
    pub name: Option<String>,
    pub description: Option<String>,
    /// Ambient light level, 0 (dark) to 1.
    pub ambient: Option<f32>,
    /// Ceiling height; absent means "as high as the tallest wall"; 0 means none.
    pub ceiling_height_m: Option<f32>,
    pub ceiling_material: Option<String>,
    #[serde(default)]
    pub materials: Vec<RawMaterial>,
    #[serde(default)]
    pub rooms: Vec<RawRoom>,
    #[serde(default)]
    pub floors: Vec<RawFloor>,
    #[serde(default)]
    pub walls: Vec<RawWall>,
    #[serde(default)]
    pub fixtures: Vec<RawFixture>,
    #[serde(default)]
    pub obstacles: Vec<RawObstacle>,
    #[serde(default)]
    pub litter: Vec<RawLitter>,
    #[serde(default)]
    pub litter_scatter: Vec<RawScatter>,
    #[serde(default)]
    pub lights: Vec<RawLight>,
    #[serde(default)]
    pub spawns: Vec<RawSpawn>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawMaterial {
    pub name: String,
    /// Linear-ish RGB in 0..1.
    pub color: [f32; 3],
    /// Second colour of two-tone textures (grout, grain, fibres).
    pub color2: Option<[f32; 3]>,
    #[serde(default)]
    pub texture: TextureKind,
    /// Size of one texture period (a tile, a plank), metres.
    pub scale_m: Option<f32>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawRoom {
    pub name: String,
    /// Inner outline of the room (the wall faces), counter-clockwise or clockwise.
    pub polygon: Vec<[f32; 2]>,
    pub wall_height_m: Option<f32>,
    pub wall_thickness_m: Option<f32>,
    pub wall_material: Option<String>,
    pub floor_material: Option<String>,
    /// Whether the outline also makes a floor (default true); set false when
    /// `[[floors]]` tile the room with several materials.
    pub floor: Option<bool>,
    /// Gaps in the outline walls (doorways, open sides).
    #[serde(default)]
    pub openings: Vec<RawOpening>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawOpening {
    /// Index of the polygon edge (edge `i` runs from vertex `i` to `i + 1`).
    pub edge: usize,
    /// Start and end of the gap, measured from the edge's first vertex.
    pub from_m: f32,
    pub to_m: f32,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawFloor {
    pub name: Option<String>,
    pub polygon: Vec<[f32; 2]>,
    pub material: Option<String>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawWall {
    pub name: String,
    /// Centre line of the wall.
    pub from: [f32; 2],
    pub to: [f32; 2],
    pub height_m: Option<f32>,
    pub thickness_m: Option<f32>,
    pub material: Option<String>,
}

#[derive(Debug, Clone, Copy, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum Face {
    /// The face on the left when looking from `from` to `to`.
    Left,
    Right,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawFixture {
    pub class: FixtureClass,
    pub name: Option<String>,
    /// Name of the wall it hangs on (`room.edge` for room outlines, e.g. `office.2`).
    pub wall: String,
    /// Centre of the fixture along the wall, from the wall's start.
    pub along_m: f32,
    /// Height of the fixture's lower edge above the floor.
    pub mount_height_m: Option<f32>,
    pub width_m: Option<f32>,
    pub height_m: Option<f32>,
    /// How far it stands out from the wall face.
    pub protrusion_m: Option<f32>,
    /// Which face of the wall; room walls default to the room's inside.
    pub face: Option<Face>,
    /// Appearance variant (`clock`, `light` for ornaments; free text otherwise).
    pub variant: Option<String>,
    pub color: Option<[f32; 3]>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawObstacle {
    pub class: ObstacleClass,
    pub name: Option<String>,
    pub position: [f32; 2],
    #[serde(default)]
    pub yaw_rad: f32,
    /// `[width, depth, height]`; round classes use width as the diameter.
    pub size_m: Option<[f32; 3]>,
    pub color: Option<[f32; 3]>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawLitter {
    pub class: LitterClass,
    pub position: [f32; 2],
    #[serde(default)]
    pub yaw_rad: f32,
    /// Footprint diameter.
    pub size_m: Option<f32>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawScatter {
    /// Axis-aligned region `[min_x, min_y]`..`[max_x, max_y]`.
    pub min: [f32; 2],
    pub max: [f32; 2],
    pub count: u32,
    /// Relative weights per class; absent means all classes equally.
    #[serde(default)]
    pub mix: BTreeMap<LitterClass, f32>,
    /// Fixed layout seed; absent means the run's seed decides.
    pub seed: Option<u64>,
    /// Minimum distance between scattered items.
    pub min_spacing_m: Option<f32>,
    /// Minimum clearance from walls and obstacles.
    pub clearance_m: Option<f32>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawLight {
    pub position: [f32; 3],
    /// Irradiance on a surface facing the light 1 m away, relative to full white.
    pub intensity: f32,
    pub color: Option<[f32; 3]>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawSpawn {
    pub name: String,
    /// `[x, y, yaw_rad]`.
    pub pose: [f32; 3],
}
