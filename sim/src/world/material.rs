//! Surface materials: colours and procedural texture kinds for the renderer.

use serde::{Deserialize, Serialize};

#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TextureKind {
    #[default]
    Flat,
    /// Painted plaster: low-frequency mottling.
    Paint,
    /// Square tiles with grout lines (`color2`).
    Tiles,
    /// Planks with grain (`color2`).
    Wood,
    /// Fine two-tone fibres.
    Carpet,
    /// Speckled grey.
    Concrete,
}

impl TextureKind {
    pub fn shader_code(self) -> u32 {
        match self {
            TextureKind::Flat => 0,
            TextureKind::Paint => 1,
            TextureKind::Tiles => 2,
            TextureKind::Wood => 3,
            TextureKind::Carpet => 4,
            TextureKind::Concrete => 5,
        }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Material {
    pub name: String,
    pub color: [f32; 3],
    pub color2: [f32; 3],
    pub texture: TextureKind,
    pub scale_m: f32,
}

impl Material {
    pub fn new(name: &str, color: [f32; 3], color2: [f32; 3], texture: TextureKind, scale_m: f32) -> Self {
        Self {
            name: name.to_string(),
            color,
            color2,
            texture,
            scale_m,
        }
    }
}

/// Materials every world can use by name without defining them.
pub fn builtin_materials() -> Vec<Material> {
    use TextureKind::*;
    vec![
        Material::new("paint_white", [0.86, 0.85, 0.81], [0.80, 0.79, 0.75], Paint, 0.8),
        Material::new("paint_beige", [0.84, 0.76, 0.60], [0.78, 0.70, 0.55], Paint, 0.8),
        Material::new("paint_blue", [0.55, 0.65, 0.78], [0.50, 0.60, 0.72], Paint, 0.8),
        Material::new("paint_green", [0.62, 0.74, 0.58], [0.57, 0.69, 0.53], Paint, 0.8),
        Material::new("paint_grey", [0.62, 0.62, 0.64], [0.57, 0.57, 0.59], Paint, 0.8),
        Material::new("concrete", [0.58, 0.57, 0.55], [0.45, 0.44, 0.43], Concrete, 0.5),
        Material::new("tiles_grey", [0.70, 0.70, 0.68], [0.42, 0.42, 0.41], Tiles, 0.5),
        Material::new("tiles_cream", [0.86, 0.82, 0.72], [0.55, 0.52, 0.46], Tiles, 0.4),
        Material::new("tiles_dark", [0.30, 0.30, 0.33], [0.55, 0.55, 0.55], Tiles, 0.6),
        Material::new("wood_oak", [0.62, 0.44, 0.26], [0.45, 0.30, 0.17], Wood, 0.18),
        Material::new("wood_walnut", [0.40, 0.27, 0.17], [0.28, 0.18, 0.11], Wood, 0.16),
        Material::new("carpet_blue", [0.22, 0.28, 0.44], [0.30, 0.36, 0.52], Carpet, 0.05),
        Material::new("carpet_grey", [0.38, 0.38, 0.40], [0.46, 0.46, 0.48], Carpet, 0.05),
        Material::new("carpet_red", [0.50, 0.16, 0.16], [0.58, 0.22, 0.20], Carpet, 0.05),
        Material::new("ceiling_white", [0.93, 0.93, 0.92], [0.90, 0.90, 0.89], Flat, 1.0),
    ]
}
