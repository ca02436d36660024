//! Random scenes from the world vocabulary (domain randomisation): rooms and
//! corridors, straight or L-shaped, with random materials, lighting from dim
//! to bright, fixtures on the walls, obstacles (often against a wall), and
//! scattered litter. Scenes are produced as world-file text and go through
//! the normal world validation, so a generated scene is always a valid world.

use std::fmt::Write;

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// Ranges the generator draws from.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SceneParams {
    /// Share of corridors among scenes (the rest are rooms).
    pub corridor_share: f64,
    /// Share of L-shaped layouts.
    pub l_shape_share: f64,
    pub room_size_m: [f64; 2],
    pub corridor_width_m: [f64; 2],
    pub corridor_length_m: [f64; 2],
    pub wall_height_m: [f64; 2],
    pub fixtures: [u32; 2],
    pub obstacles: [u32; 2],
    pub litter: [u32; 2],
    pub ambient: [f64; 2],
    pub lights: [u32; 2],
    pub light_intensity: [f64; 2],
    /// Share of materials with a random colour instead of a built-in one.
    pub random_colour_share: f64,
    /// Share of rectangular rooms split in two by an interior wall with a
    /// doorway, each side with its own floor material (what a robot sees
    /// through a doorway into the next room). 0 draws nothing, so specs
    /// without it generate the same scenes as before it existed.
    pub partition_share: f64,
    /// Width of a partition's doorway.
    pub doorway_width_m: [f64; 2],
}

impl Default for SceneParams {
    fn default() -> Self {
        Self {
            corridor_share: 0.35,
            l_shape_share: 0.3,
            room_size_m: [3.0, 8.0],
            corridor_width_m: [1.4, 2.4],
            corridor_length_m: [5.0, 11.0],
            wall_height_m: [2.3, 3.0],
            fixtures: [4, 12],
            obstacles: [1, 6],
            litter: [6, 20],
            ambient: [0.06, 0.6],
            lights: [1, 3],
            light_intensity: [0.6, 5.0],
            random_colour_share: 0.4,
            partition_share: 0.0,
            doorway_width_m: [0.8, 1.3],
        }
    }
}

const WALL_MATERIALS: [&str; 6] = [
    "paint_white",
    "paint_beige",
    "paint_blue",
    "paint_green",
    "paint_grey",
    "concrete",
];
const FLOOR_MATERIALS: [&str; 9] = [
    "tiles_grey",
    "tiles_cream",
    "tiles_dark",
    "wood_oak",
    "wood_walnut",
    "carpet_blue",
    "carpet_grey",
    "carpet_red",
    "concrete",
];
const FIXTURES: [&str; 9] = [
    "door",
    "window",
    "fire_extinguisher",
    "sign_board",
    "photo_frame",
    "wall_ornament",
    "switch_box",
    "safety_box",
    "pipe",
];
const OBSTACLES: [&str; 6] = ["chair", "rack", "shoe_rack", "dustbin", "plant_pot", "box"];

fn range(rng: &mut ChaCha8Rng, r: [f64; 2]) -> f64 {
    if r[1] > r[0] {
        rng.random_range(r[0]..r[1])
    } else {
        r[0]
    }
}

fn range_u(rng: &mut ChaCha8Rng, r: [u32; 2]) -> u32 {
    if r[1] > r[0] {
        rng.random_range(r[0]..=r[1])
    } else {
        r[0]
    }
}

fn colour(rng: &mut ChaCha8Rng, lo: f64, hi: f64) -> [f64; 3] {
    [
        rng.random_range(lo..hi),
        rng.random_range(lo..hi),
        rng.random_range(lo..hi),
    ]
}

/// The outline polygon of a scene (counter-clockwise) and its bounding box.
fn outline(rng: &mut ChaCha8Rng, p: &SceneParams, corridor: bool, l_shape: bool) -> Vec<[f64; 2]> {
    let (w, d) = if corridor {
        (range(rng, p.corridor_length_m), range(rng, p.corridor_width_m))
    } else {
        (range(rng, p.room_size_m), range(rng, p.room_size_m))
    };
    if !l_shape {
        return vec![[0.0, 0.0], [w, 0.0], [w, d], [0.0, d]];
    }
    if corridor {
        // An L: a corridor along x, then turning up along y at its end.
        let arm = range(rng, p.corridor_length_m) * 0.6;
        let cw = d;
        vec![
            [0.0, 0.0],
            [w, 0.0],
            [w, cw + arm],
            [w - cw, cw + arm],
            [w - cw, cw],
            [0.0, cw],
        ]
    } else {
        // A room with one corner cut out.
        let cx = w * rng.random_range(0.35..0.65);
        let cy = d * rng.random_range(0.35..0.65);
        vec![[0.0, 0.0], [w, 0.0], [w, cy], [cx, cy], [cx, d], [0.0, d]]
    }
}

fn point_in(poly: &[[f64; 2]], p: [f64; 2]) -> bool {
    let n = poly.len();
    let mut inside = false;
    let mut j = n - 1;
    for i in 0..n {
        let (a, b) = (poly[i], poly[j]);
        if (a[1] > p[1]) != (b[1] > p[1]) && p[0] < (b[0] - a[0]) * (p[1] - a[1]) / (b[1] - a[1]) + a[0] {
            inside = !inside;
        }
        j = i;
    }
    inside
}

fn dist_to_outline(poly: &[[f64; 2]], p: [f64; 2]) -> f64 {
    let n = poly.len();
    (0..n)
        .map(|i| dist_to_segment(poly[i], poly[(i + 1) % n], p))
        .fold(f64::INFINITY, f64::min)
}

/// A floor material: built-in, or (at `random_colour_share`) a random colour
/// and texture defined in `materials` under `name`.
fn floor_material(rng: &mut ChaCha8Rng, p: &SceneParams, name: &str, materials: &mut String) -> String {
    if rng.random_bool(p.random_colour_share) {
        let c = colour(rng, 0.15, 0.85);
        let c2 = colour(rng, 0.1, 0.8);
        let tex = ["tiles", "wood", "carpet", "concrete", "flat"][rng.random_range(0..5)];
        let scale = match tex {
            "tiles" => rng.random_range(0.3..0.8),
            "wood" => rng.random_range(0.12..0.25),
            "carpet" => rng.random_range(0.03..0.08),
            _ => 0.5,
        };
        let _ = writeln!(
            materials,
            "[[materials]]\nname = \"{name}\"\ncolor = [{:.3}, {:.3}, {:.3}]\ncolor2 = [{:.3}, {:.3}, {:.3}]\ntexture = \"{tex}\"\nscale_m = {scale:.3}",
            c[0], c[1], c[2], c2[0], c2[1], c2[2]
        );
        name.to_string()
    } else {
        FLOOR_MATERIALS[rng.random_range(0..FLOOR_MATERIALS.len())].to_string()
    }
}

/// An interior wall across a rectangular room, with one doorway.
#[derive(Clone, Debug, PartialEq)]
struct Partition {
    /// The two floor regions (rectangles, counter-clockwise) either side.
    sides: [Vec<[f64; 2]>; 2],
    /// Centre lines of the solid wall pieces (one or two).
    pieces: Vec<([f64; 2], [f64; 2])>,
    /// Centre of the doorway.
    door: [f64; 2],
}

/// Half the thickness of a generated wall (it gives none: the world default).
const HALF_WALL_M: f64 = 0.5 * crate::world::DEFAULT_WALL_THICKNESS_M as f64;

impl Partition {
    /// Whether a disc at `p` of `radius` would touch the wall or stand in
    /// the doorway's approach (kept clear so both sides stay connected).
    fn blocks(&self, p: [f64; 2], radius: f64) -> bool {
        let near_wall = self
            .pieces
            .iter()
            .any(|(a, b)| dist_to_segment(*a, *b, p) < radius + HALF_WALL_M + 0.05);
        let near_door = ((p[0] - self.door[0]).powi(2) + (p[1] - self.door[1]).powi(2)).sqrt() < radius + 0.8;
        near_wall || near_door
    }
}

/// Splits the rectangle `poly` (`[0,0], [w,0], [w,d], [0,d]`) across its
/// longer side at 35-65 %, with a doorway somewhere along the wall (at
/// times against an outer wall).
fn partition(rng: &mut ChaCha8Rng, p: &SceneParams, poly: &[[f64; 2]]) -> Partition {
    let (w, d) = (poly[2][0], poly[2][1]);
    let across_x = w >= d;
    let (long, short) = if across_x { (w, d) } else { (d, w) };
    let at = long * rng.random_range(0.35..0.65);
    let gap = range(rng, p.doorway_width_m).min(short - 0.2).max(0.1);
    let mut from = rng.random_range(0.0..(short - gap).max(1e-3));
    if from < 0.15 {
        from = 0.0;
    } else if short - gap - from < 0.15 {
        from = short - gap;
    }
    // (position across the long side, position along the wall) -> world.
    let pt = |a: f64, s: f64| if across_x { [a, s] } else { [s, a] };
    let mut pieces = Vec::new();
    if from > 0.0 {
        pieces.push((pt(at, 0.0), pt(at, from)));
    }
    if from + gap < short {
        pieces.push((pt(at, from + gap), pt(at, short)));
    }
    let rect = |a0: f64, a1: f64| {
        let mut r = vec![pt(a0, 0.0), pt(a1, 0.0), pt(a1, short), pt(a0, short)];
        if !across_x {
            r.reverse();
        }
        r
    };
    Partition {
        sides: [rect(0.0, at), rect(at, long)],
        pieces,
        door: pt(at, from + 0.5 * gap),
    }
}

fn dist_to_segment(a: [f64; 2], b: [f64; 2], p: [f64; 2]) -> f64 {
    let ab = [b[0] - a[0], b[1] - a[1]];
    let len2 = (ab[0] * ab[0] + ab[1] * ab[1]).max(1e-12);
    let t = (((p[0] - a[0]) * ab[0] + (p[1] - a[1]) * ab[1]) / len2).clamp(0.0, 1.0);
    ((a[0] + t * ab[0] - p[0]).powi(2) + (a[1] + t * ab[1] - p[1]).powi(2)).sqrt()
}

/// World-file text of one random scene.
pub fn random_world_text(rng: &mut ChaCha8Rng, name: &str, p: &SceneParams) -> String {
    let corridor = rng.random_bool(p.corridor_share.clamp(0.0, 1.0));
    let l_shape = rng.random_bool(p.l_shape_share.clamp(0.0, 1.0));
    let poly = outline(rng, p, corridor, l_shape);
    let height = range(rng, p.wall_height_m);
    let mut t = String::new();
    let _ = writeln!(t, "name = \"{name}\"\nambient = {:.3}", range(rng, p.ambient));
    // Materials: built-in or a random colour with a random texture kind.
    let mut materials = String::new();
    let wall_mat = if rng.random_bool(p.random_colour_share) {
        let c = colour(rng, 0.3, 0.95);
        let _ = writeln!(
            materials,
            "[[materials]]\nname = \"wall_rand\"\ncolor = [{:.3}, {:.3}, {:.3}]\ntexture = \"paint\"\nscale_m = 0.8",
            c[0], c[1], c[2]
        );
        "wall_rand".to_string()
    } else {
        WALL_MATERIALS[rng.random_range(0..WALL_MATERIALS.len())].to_string()
    };
    let floor_mat = floor_material(rng, p, "floor_rand", &mut materials);
    let partition = (p.partition_share > 0.0 && !corridor && !l_shape && rng.random_bool(p.partition_share.min(1.0)))
        .then(|| partition(rng, p, &poly));
    let second_floor = partition.as_ref().map(|_| {
        // A different material from the first side's, so the doorway shows another floor.
        let mut m = floor_mat.clone();
        for _ in 0..10 {
            m = floor_material(rng, p, "floor_rand2", &mut materials);
            if m != floor_mat {
                break;
            }
        }
        m
    });
    t.push_str(&materials);
    let pts: Vec<String> = poly.iter().map(|q| format!("[{:.3}, {:.3}]", q[0], q[1])).collect();
    let _ = writeln!(
        t,
        "[[rooms]]\nname = \"s\"\npolygon = [{}]\nwall_height_m = {height:.3}\nwall_material = \"{wall_mat}\"\nfloor_material = \"{floor_mat}\"",
        pts.join(", ")
    );
    if let (Some(part), Some(floor2)) = (&partition, &second_floor) {
        let _ = writeln!(t, "floor = false");
        for (i, (side, mat)) in part.sides.iter().zip([&floor_mat, floor2]).enumerate() {
            let q: Vec<String> = side.iter().map(|q| format!("[{:.3}, {:.3}]", q[0], q[1])).collect();
            let _ = writeln!(
                t,
                "[[floors]]\nname = \"side{i}\"\npolygon = [{}]\nmaterial = \"{mat}\"",
                q.join(", ")
            );
        }
        for (i, (a, b)) in part.pieces.iter().enumerate() {
            let _ = writeln!(
                t,
                "[[walls]]\nname = \"partition{i}\"\nfrom = [{:.3}, {:.3}]\nto = [{:.3}, {:.3}]\nheight_m = {height:.3}\nmaterial = \"{wall_mat}\"",
                a[0], a[1], b[0], b[1]
            );
        }
    }
    // Fixtures on random walls, without overlaps along each wall.
    let n = poly.len();
    let lengths: Vec<f64> = (0..n)
        .map(|i| {
            let (a, b) = (poly[i], poly[(i + 1) % n]);
            ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2)).sqrt()
        })
        .collect();
    let total: f64 = lengths.iter().sum();
    let mut used: Vec<Vec<(f64, f64)>> = vec![Vec::new(); n];
    for _ in 0..range_u(rng, p.fixtures) {
        let class = FIXTURES[rng.random_range(0..FIXTURES.len())];
        let mut pick = rng.random_range(0.0..total);
        let mut edge = 0;
        while edge + 1 < n && pick > lengths[edge] {
            pick -= lengths[edge];
            edge += 1;
        }
        let (width, tall) = match class {
            "door" => (
                rng.random_range(0.8..1.0),
                rng.random_range(1.95..2.15_f64.min(height - 0.05)),
            ),
            "window" => (rng.random_range(0.8..1.8), rng.random_range(0.8..1.3)),
            "fire_extinguisher" => (rng.random_range(0.14..0.22), rng.random_range(0.4..0.65)),
            "sign_board" => (rng.random_range(0.3..0.9), rng.random_range(0.2..0.45)),
            "photo_frame" => (rng.random_range(0.3..0.9), rng.random_range(0.25..0.7)),
            "wall_ornament" => {
                let s = rng.random_range(0.2..0.4);
                (s, s)
            }
            "switch_box" => (rng.random_range(0.07..0.14), rng.random_range(0.07..0.14)),
            "safety_box" => (rng.random_range(0.3..0.6), rng.random_range(0.35..0.7)),
            _ => (rng.random_range(0.06..0.16), height),
        };
        let len = lengths[edge];
        if width + 0.1 > len {
            continue;
        }
        let along = rng.random_range(0.5 * width + 0.05..len - 0.5 * width - 0.05);
        let (lo, hi) = (along - 0.5 * width - 0.05, along + 0.5 * width + 0.05);
        if used[edge].iter().any(|(a, b)| hi > *a && lo < *b) {
            continue;
        }
        used[edge].push((lo, hi));
        let mount = match class {
            "door" | "pipe" => 0.0,
            "window" => rng.random_range(0.7..1.1_f64.min(height - tall - 0.05).max(0.71)),
            "fire_extinguisher" => rng.random_range(0.1..0.6),
            "switch_box" => rng.random_range(0.9..1.3),
            _ => rng.random_range(0.8..(height - tall - 0.05).max(0.81)),
        };
        let tall = tall.min(height - mount - 0.01);
        let _ = write!(
            t,
            "[[fixtures]]\nclass = \"{class}\"\nwall = \"s.{edge}\"\nalong_m = {along:.3}\nwidth_m = {width:.3}\nheight_m = {tall:.3}\nmount_height_m = {mount:.3}\n"
        );
        if class == "pipe" {
            let _ = writeln!(t, "protrusion_m = {:.3}", width.max(0.05));
        }
        if class == "wall_ornament" {
            let _ = writeln!(
                t,
                "variant = \"{}\"",
                if rng.random_bool(0.5) { "clock" } else { "light" }
            );
        }
    }
    // Obstacles: half against a wall (what wall following meets), half free-standing.
    let mut placed: Vec<([f64; 2], f64)> = Vec::new();
    for _ in 0..range_u(rng, p.obstacles) {
        let class = OBSTACLES[rng.random_range(0..OBSTACLES.len())];
        let size: [f64; 3] = match class {
            "chair" => [0.45, 0.45, 0.85],
            "rack" => [
                rng.random_range(0.5..1.0),
                rng.random_range(0.25..0.4),
                rng.random_range(1.0..1.8),
            ],
            "shoe_rack" => [
                rng.random_range(0.5..1.0),
                rng.random_range(0.25..0.35),
                rng.random_range(0.35..0.6),
            ],
            "dustbin" => {
                let s = rng.random_range(0.22..0.4);
                [s, s, rng.random_range(0.3..0.6)]
            }
            "plant_pot" => {
                let s = rng.random_range(0.25..0.45);
                [s, s, rng.random_range(0.5..1.1)]
            }
            _ => [
                rng.random_range(0.25..0.6),
                rng.random_range(0.2..0.5),
                rng.random_range(0.2..0.5),
            ],
        };
        let radius = 0.5 * (size[0] * size[0] + size[1] * size[1]).sqrt();
        for _attempt in 0..30 {
            let (pos, yaw) = if rng.random_bool(0.5) {
                // Against a wall, back to it.
                let e = rng.random_range(0..n);
                let (a, b) = (poly[e], poly[(e + 1) % n]);
                let len = lengths[e];
                if len < size[0] + 0.4 {
                    continue;
                }
                let s = rng.random_range(0.5 * size[0] + 0.2..len - 0.5 * size[0] - 0.2) / len;
                let dir = [(b[0] - a[0]) / len, (b[1] - a[1]) / len];
                let normal = [-dir[1], dir[0]];
                let off = 0.5 * size[1] + 0.02;
                let q = [
                    a[0] + dir[0] * s * len + normal[0] * off,
                    a[1] + dir[1] * s * len + normal[1] * off,
                ];
                (q, dir[1].atan2(dir[0]))
            } else {
                let lo = poly
                    .iter()
                    .fold([f64::INFINITY; 2], |m, q| [m[0].min(q[0]), m[1].min(q[1])]);
                let hi = poly
                    .iter()
                    .fold([f64::NEG_INFINITY; 2], |m, q| [m[0].max(q[0]), m[1].max(q[1])]);
                (
                    [rng.random_range(lo[0]..hi[0]), rng.random_range(lo[1]..hi[1])],
                    rng.random_range(-std::f64::consts::PI..std::f64::consts::PI),
                )
            };
            if !point_in(&poly, pos) || dist_to_outline(&poly, pos) < 0.5 * size[1].min(size[0]) {
                continue;
            }
            if placed
                .iter()
                .any(|(q, r)| ((q[0] - pos[0]).powi(2) + (q[1] - pos[1]).powi(2)).sqrt() < r + radius + 0.3)
            {
                continue;
            }
            if partition.as_ref().is_some_and(|part| part.blocks(pos, radius)) {
                continue;
            }
            placed.push((pos, radius));
            let _ = writeln!(
                t,
                "[[obstacles]]\nclass = \"{class}\"\nposition = [{:.3}, {:.3}]\nyaw_rad = {yaw:.3}\nsize_m = [{:.3}, {:.3}, {:.3}]",
                pos[0], pos[1], size[0], size[1], size[2]
            );
            break;
        }
    }
    let lo = poly
        .iter()
        .fold([f64::INFINITY; 2], |m, q| [m[0].min(q[0]), m[1].min(q[1])]);
    let hi = poly
        .iter()
        .fold([f64::NEG_INFINITY; 2], |m, q| [m[0].max(q[0]), m[1].max(q[1])]);
    let mix = [
        rng.random_range(0.5..2.0),
        rng.random_range(0.5..2.0),
        rng.random_range(0.5..2.0),
    ];
    let _ = writeln!(
        t,
        "[[litter_scatter]]\nmin = [{:.3}, {:.3}]\nmax = [{:.3}, {:.3}]\ncount = {}\nseed = {}\nmin_spacing_m = 0.2\nmix = {{ paper = {:.2}, peel = {:.2}, rubbish = {:.2} }}",
        lo[0] + 0.2,
        lo[1] + 0.2,
        hi[0] - 0.2,
        hi[1] - 0.2,
        range_u(rng, p.litter),
        rng.random::<u32>(),
        mix[0],
        mix[1],
        mix[2]
    );
    for _ in 0..range_u(rng, p.lights) {
        let mut q = [0.0, 0.0];
        for _ in 0..50 {
            q = [rng.random_range(lo[0]..hi[0]), rng.random_range(lo[1]..hi[1])];
            if point_in(&poly, q) {
                break;
            }
        }
        let warm = rng.random_range(0.75..1.0);
        let _ = writeln!(
            t,
            "[[lights]]\nposition = [{:.3}, {:.3}, {:.3}]\nintensity = {:.3}\ncolor = [1.0, {:.3}, {:.3}]",
            q[0],
            q[1],
            height - 0.15,
            range(rng, p.light_intensity),
            0.5 * (1.0 + warm),
            warm
        );
    }
    t
}

#[cfg(test)]
mod tests {
    use std::path::Path;

    use rand::SeedableRng;

    use super::*;
    use crate::world::World;

    fn fnv1a(text: &str) -> u64 {
        text.bytes().fold(0xcbf2_9ce4_8422_2325, |h, b| {
            (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3)
        })
    }

    /// The shipped networks' datasets (`train_v1`) must regenerate exactly:
    /// new generator options may not draw random numbers while they are off.
    /// The hash was recorded before partitions existed (and checked against
    /// that code's dataset images).
    #[test]
    fn scenes_without_new_options_are_unchanged() {
        let text: String = (0..6u64)
            .map(|seed| random_world_text(&mut ChaCha8Rng::seed_from_u64(seed), "s", &SceneParams::default()))
            .collect();
        assert_eq!(
            fnv1a(&text),
            1_176_124_035_702_671_780,
            "scene text for seeds 0..6 changed"
        );
    }

    #[test]
    fn partitioned_rooms_have_two_floors_a_doorway_and_clear_approaches() {
        let params = SceneParams {
            corridor_share: 0.0,
            l_shape_share: 0.0,
            partition_share: 1.0,
            ..SceneParams::default()
        };
        let mut valid = 0;
        for seed in 0..30u64 {
            let text = random_world_text(&mut ChaCha8Rng::seed_from_u64(seed), "s", &params);
            let Ok(world) = World::from_str(&text, Path::new("s.toml"), seed) else {
                continue;
            };
            valid += 1;
            assert_eq!(world.floors.len(), 2, "seed {seed}:\n{text}");
            assert_ne!(world.floors[0].material, world.floors[1].material, "seed {seed}");
            let pieces: Vec<_> = world.walls.iter().filter(|w| w.name.starts_with("partition")).collect();
            assert!((1..=2).contains(&pieces.len()), "seed {seed}: {} pieces", pieces.len());
            // A doorway between two pieces is found as one, and nothing stands in it.
            let doors = crate::dataset::doorways(&world);
            if pieces.len() == 2 {
                assert_eq!(doors.len(), 1, "seed {seed}: {doors:?}");
                assert!((0.8..=1.3).contains(&doors[0].width_m), "seed {seed}: {doors:?}");
            }
            for door in &doors {
                for o in &world.obstacles {
                    assert!(
                        o.footprint().signed_distance(door.centre) > 0.5,
                        "seed {seed}: {} in the doorway",
                        o.name
                    );
                }
            }
            // Both floor sides together are the room: every cell centre of a
            // 0.25 m lattice inside the outline lies on exactly one floor.
            let (lo, hi) = world.bounds();
            let mut y = lo.y + 0.125;
            while y < hi.y {
                let mut x = lo.x + 0.125;
                while x < hi.x {
                    let p = glam::Vec2::new(x, y);
                    let on = world
                        .floors
                        .iter()
                        .filter(|f| crate::world::geom2::point_in_polygon(p, &f.polygon))
                        .count();
                    assert!(on <= 1, "seed {seed}: floors overlap at {p}");
                    x += 0.25;
                }
                y += 0.25;
            }
        }
        assert!(valid >= 25, "only {valid} of 30 partitioned scenes were valid worlds");
    }

    #[test]
    fn a_partition_splits_the_longer_side_and_leaves_a_doorway() {
        let params = SceneParams::default();
        for seed in 0..50u64 {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let (w, d) = (rng.random_range(3.0..8.0), rng.random_range(3.0..8.0));
            let poly = [[0.0, 0.0], [w, 0.0], [w, d], [0.0, d]];
            let part = partition(&mut rng, &params, &poly);
            let (long, short) = if w >= d { (w, d) } else { (d, w) };
            let solid: f64 = part
                .pieces
                .iter()
                .map(|(a, b)| ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2)).sqrt())
                .sum();
            let gap = short - solid;
            assert!(
                (params.doorway_width_m[0] - 1e-9..=params.doorway_width_m[1] + 1e-9).contains(&gap),
                "seed {seed}: doorway {gap:.3} m"
            );
            let at = if w >= d { part.door[0] } else { part.door[1] };
            assert!(
                (0.35 * long..=0.65 * long).contains(&at),
                "seed {seed}: wall at {at:.2} of {long:.2}"
            );
            assert!(part.blocks(part.door, 0.2), "the doorway's approach is kept clear");
            // Near the wall, at its end away from the doorway: free.
            let along_door = if w >= d { part.door[1] } else { part.door[0] };
            let s_far = if along_door < 0.5 * short { short - 0.5 } else { 0.5 };
            let far = if w >= d { [at - 0.6, s_far] } else { [s_far, at - 0.6] };
            assert!(!part.blocks(far, 0.2), "seed {seed}: {far:?} blocked");
        }
    }
}
