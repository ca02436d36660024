//! Semantic classes of everything a world can hold.

use navigator::perception::{LitterClass, SegClass, WallObjectClass};
use serde::{Deserialize, Serialize};

/// Fine-grained semantic class, as written to semantic maps (one byte per pixel).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
#[repr(u8)]
pub enum SemanticClass {
    /// Nothing rendered (outside every surface).
    Void = 0,
    Floor = 1,
    Wall = 2,
    Ceiling = 3,
    Door = 4,
    Window = 5,
    FireExtinguisher = 6,
    SignBoard = 7,
    PhotoFrame = 8,
    WallOrnament = 9,
    SwitchBox = 10,
    SafetyBox = 11,
    Pipe = 12,
    Chair = 13,
    Rack = 14,
    ShoeRack = 15,
    Dustbin = 16,
    PlantPot = 17,
    Box = 18,
    Paper = 19,
    Peel = 20,
    Rubbish = 21,
}

impl SemanticClass {
    pub const COUNT: usize = 22;

    pub const ALL: [SemanticClass; Self::COUNT] = [
        SemanticClass::Void,
        SemanticClass::Floor,
        SemanticClass::Wall,
        SemanticClass::Ceiling,
        SemanticClass::Door,
        SemanticClass::Window,
        SemanticClass::FireExtinguisher,
        SemanticClass::SignBoard,
        SemanticClass::PhotoFrame,
        SemanticClass::WallOrnament,
        SemanticClass::SwitchBox,
        SemanticClass::SafetyBox,
        SemanticClass::Pipe,
        SemanticClass::Chair,
        SemanticClass::Rack,
        SemanticClass::ShoeRack,
        SemanticClass::Dustbin,
        SemanticClass::PlantPot,
        SemanticClass::Box,
        SemanticClass::Paper,
        SemanticClass::Peel,
        SemanticClass::Rubbish,
    ];

    pub fn from_u8(v: u8) -> Option<SemanticClass> {
        Self::ALL.get(usize::from(v)).copied()
    }

    pub fn name(self) -> &'static str {
        match self {
            SemanticClass::Void => "void",
            SemanticClass::Floor => "floor",
            SemanticClass::Wall => "wall",
            SemanticClass::Ceiling => "ceiling",
            SemanticClass::Door => "door",
            SemanticClass::Window => "window",
            SemanticClass::FireExtinguisher => "fire_extinguisher",
            SemanticClass::SignBoard => "sign_board",
            SemanticClass::PhotoFrame => "photo_frame",
            SemanticClass::WallOrnament => "wall_ornament",
            SemanticClass::SwitchBox => "switch_box",
            SemanticClass::SafetyBox => "safety_box",
            SemanticClass::Pipe => "pipe",
            SemanticClass::Chair => "chair",
            SemanticClass::Rack => "rack",
            SemanticClass::ShoeRack => "shoe_rack",
            SemanticClass::Dustbin => "dustbin",
            SemanticClass::PlantPot => "plant_pot",
            SemanticClass::Box => "box",
            SemanticClass::Paper => "paper",
            SemanticClass::Peel => "peel",
            SemanticClass::Rubbish => "rubbish",
        }
    }

    /// The wall/floor/other class the segmenter is trained and scored on.
    /// Things mounted flat on the wall count as wall (the line between wall
    /// and floor is what the follower needs); anything standing on the floor,
    /// litter included, is "other".
    pub fn seg_class(self) -> SegClass {
        match self {
            SemanticClass::Floor => SegClass::Floor,
            SemanticClass::Wall
            | SemanticClass::Door
            | SemanticClass::Window
            | SemanticClass::SignBoard
            | SemanticClass::PhotoFrame
            | SemanticClass::WallOrnament
            | SemanticClass::SwitchBox
            | SemanticClass::SafetyBox
            | SemanticClass::FireExtinguisher
            | SemanticClass::Pipe => SegClass::Wall,
            _ => SegClass::Other,
        }
    }

    /// The wall-following paper's detector class, for classes it detects.
    pub fn wall_object_class(self) -> Option<WallObjectClass> {
        Some(match self {
            SemanticClass::FireExtinguisher => WallObjectClass::FireExtinguisher,
            SemanticClass::SignBoard => WallObjectClass::SignBoard,
            SemanticClass::PhotoFrame => WallObjectClass::PhotoFrame,
            SemanticClass::WallOrnament | SemanticClass::Pipe => WallObjectClass::WallOrnament,
            SemanticClass::SwitchBox | SemanticClass::SafetyBox => WallObjectClass::SwitchSafetyBox,
            SemanticClass::Chair | SemanticClass::Rack | SemanticClass::ShoeRack | SemanticClass::Box => {
                WallObjectClass::Furniture
            }
            SemanticClass::Door | SemanticClass::Window => WallObjectClass::WindowDoor,
            SemanticClass::Dustbin | SemanticClass::PlantPot => WallObjectClass::DustbinPlantPot,
            _ => return None,
        })
    }

    pub fn litter_class(self) -> Option<LitterClass> {
        match self {
            SemanticClass::Paper => Some(LitterClass::Paper),
            SemanticClass::Peel => Some(LitterClass::Peel),
            SemanticClass::Rubbish => Some(LitterClass::Rubbish),
            _ => None,
        }
    }

    /// A distinct display colour for semantic-map dumps.
    pub fn palette_rgb(self) -> [u8; 3] {
        match self {
            SemanticClass::Void => [0, 0, 0],
            SemanticClass::Floor => [128, 64, 128],
            SemanticClass::Wall => [70, 70, 70],
            SemanticClass::Ceiling => [180, 180, 220],
            SemanticClass::Door => [190, 153, 153],
            SemanticClass::Window => [0, 190, 255],
            SemanticClass::FireExtinguisher => [255, 0, 0],
            SemanticClass::SignBoard => [250, 170, 30],
            SemanticClass::PhotoFrame => [220, 220, 0],
            SemanticClass::WallOrnament => [107, 142, 35],
            SemanticClass::SwitchBox => [152, 251, 152],
            SemanticClass::SafetyBox => [70, 130, 180],
            SemanticClass::Pipe => [220, 20, 60],
            SemanticClass::Chair => [119, 11, 32],
            SemanticClass::Rack => [0, 0, 142],
            SemanticClass::ShoeRack => [0, 60, 100],
            SemanticClass::Dustbin => [0, 80, 100],
            SemanticClass::PlantPot => [0, 160, 60],
            SemanticClass::Box => [160, 110, 40],
            SemanticClass::Paper => [255, 255, 255],
            SemanticClass::Peel => [255, 230, 0],
            SemanticClass::Rubbish => [255, 0, 255],
        }
    }
}

/// Things mounted on a wall.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FixtureClass {
    Door,
    Window,
    FireExtinguisher,
    SignBoard,
    PhotoFrame,
    WallOrnament,
    SwitchBox,
    SafetyBox,
    Pipe,
}

impl FixtureClass {
    pub fn semantic(self) -> SemanticClass {
        match self {
            FixtureClass::Door => SemanticClass::Door,
            FixtureClass::Window => SemanticClass::Window,
            FixtureClass::FireExtinguisher => SemanticClass::FireExtinguisher,
            FixtureClass::SignBoard => SemanticClass::SignBoard,
            FixtureClass::PhotoFrame => SemanticClass::PhotoFrame,
            FixtureClass::WallOrnament => SemanticClass::WallOrnament,
            FixtureClass::SwitchBox => SemanticClass::SwitchBox,
            FixtureClass::SafetyBox => SemanticClass::SafetyBox,
            FixtureClass::Pipe => SemanticClass::Pipe,
        }
    }

    /// Default `(mount height, width, height, protrusion)` in metres.
    pub fn default_dimensions_m(self) -> [f32; 4] {
        match self {
            FixtureClass::Door => [0.0, 0.9, 2.05, 0.03],
            FixtureClass::Window => [0.9, 1.2, 1.1, 0.05],
            FixtureClass::FireExtinguisher => [0.3, 0.18, 0.55, 0.18],
            FixtureClass::SignBoard => [1.4, 0.5, 0.3, 0.02],
            FixtureClass::PhotoFrame => [1.2, 0.5, 0.4, 0.03],
            FixtureClass::WallOrnament => [1.6, 0.3, 0.3, 0.05],
            FixtureClass::SwitchBox => [1.1, 0.09, 0.09, 0.02],
            FixtureClass::SafetyBox => [1.0, 0.4, 0.5, 0.15],
            FixtureClass::Pipe => [0.0, 0.11, 2.4, 0.11],
        }
    }
}

/// Things standing on the floor that the robot must not hit.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ObstacleClass {
    Chair,
    Rack,
    ShoeRack,
    Dustbin,
    PlantPot,
    Box,
}

impl ObstacleClass {
    pub fn semantic(self) -> SemanticClass {
        match self {
            ObstacleClass::Chair => SemanticClass::Chair,
            ObstacleClass::Rack => SemanticClass::Rack,
            ObstacleClass::ShoeRack => SemanticClass::ShoeRack,
            ObstacleClass::Dustbin => SemanticClass::Dustbin,
            ObstacleClass::PlantPot => SemanticClass::PlantPot,
            ObstacleClass::Box => SemanticClass::Box,
        }
    }

    /// Round obstacles use `size_m[0]` as their diameter.
    pub fn is_round(self) -> bool {
        matches!(self, ObstacleClass::Dustbin | ObstacleClass::PlantPot)
    }

    /// Default `[width (x), depth (y), height]` in metres.
    pub fn default_size_m(self) -> [f32; 3] {
        match self {
            ObstacleClass::Chair => [0.45, 0.45, 0.85],
            ObstacleClass::Rack => [0.8, 0.35, 1.6],
            ObstacleClass::ShoeRack => [0.8, 0.3, 0.5],
            ObstacleClass::Dustbin => [0.3, 0.3, 0.45],
            ObstacleClass::PlantPot => [0.35, 0.35, 0.8],
            ObstacleClass::Box => [0.4, 0.3, 0.3],
        }
    }
}

/// Semantic class of a litter item.
pub fn litter_semantic(class: LitterClass) -> SemanticClass {
    match class {
        LitterClass::Paper => SemanticClass::Paper,
        LitterClass::Peel => SemanticClass::Peel,
        LitterClass::Rubbish => SemanticClass::Rubbish,
    }
}

/// Default footprint diameter of a litter item, metres.
pub fn litter_default_size_m(class: LitterClass) -> f32 {
    match class {
        LitterClass::Paper => 0.08,
        LitterClass::Peel => 0.12,
        LitterClass::Rubbish => 0.07,
    }
}
