//! Rendering contract: geometry against analytic values, label consistency,
//! determinism, and golden images (CI runs these on llvmpipe).

use std::path::{Path, PathBuf};
use std::sync::{Arc, OnceLock};

use glam::{Affine3A, Vec3};
use navigator::Pose2;
use navigator::geometry::{CameraIntrinsics, robot_from_camera_pan_tilt};
use sim::render::{CameraView, Gpu, RenderedFrame, Renderer, Shading};
use sim::world::{SemanticClass, World};

fn gpu() -> Arc<Gpu> {
    static GPU: OnceLock<Arc<Gpu>> = OnceLock::new();
    GPU.get_or_init(|| Gpu::new().unwrap_or_else(|e| panic!("{e}"))).clone()
}

fn world(text: &str) -> World {
    World::from_str(text, Path::new("inline.toml"), 0).unwrap_or_else(|e| panic!("{e}"))
}

/// Camera at `pose` (robot frame on the floor), optical centre `height_m` up, level.
fn view(k: CameraIntrinsics, pose: Pose2, height_m: f32, pan: f32, tilt: f32) -> CameraView {
    CameraView {
        intrinsics: k,
        world_from_camera: sim::sensor::world_from_robot(&pose)
            * robot_from_camera_pan_tilt(Vec3::new(0.0, 0.0, height_m), pan, tilt),
    }
}

const ROOM: &str = r#"
ambient = 0.5
[[rooms]]
name = "r"
polygon = [[-1, -5], [3, -5], [3, 5], [-1, 5]]
wall_height_m = 2.5
"#;

#[test]
fn wall_depth_matches_ray_plane_distance_at_every_pixel() {
    let w = world(ROOM);
    let mut r = Renderer::new(gpu(), &w).expect("renderer");
    let far_wall = w.wall_index("r.1").expect("east wall");
    let far_id = w.walls[far_wall].instance;
    for (yaw, tilt) in [(0.0f64, 0.0f32), (0.35, -0.2), (-0.5, 0.15)] {
        let k = CameraIntrinsics::from_hfov(160, 120, 1.0);
        let v = view(k, Pose2::new(0.2, 0.3, yaw), 0.5, 0.0, tilt);
        let f = r.render(&v).expect("render");
        let eye = Vec3::from(v.world_from_camera.translation);
        let mut checked = 0;
        for y in 0..120u32 {
            for x in 0..160u32 {
                if f.instance.get(x, y) != Some(&far_id) {
                    continue;
                }
                let ray_cam = k.ray(x as f32 + 0.5, y as f32 + 0.5);
                let ray_world = v.world_from_camera.transform_vector3(ray_cam);
                // Inner face of the east wall is the plane x = 3.
                let t = (3.0 - eye.x) / ray_world.x;
                let expected = t; // ray has z = 1 in the camera frame: t is the optical-axis depth
                let got = *f.depth.get(x, y).expect("in image");
                assert!(
                    (got - expected).abs() <= 0.001 + 0.001 * expected,
                    "pixel ({x},{y}) yaw {yaw}: depth {got} vs analytic {expected}"
                );
                checked += 1;
            }
        }
        assert!(checked > 3000, "too few wall pixels checked: {checked}");
    }
}

#[test]
fn box_of_known_size_lands_on_expected_pixels() {
    let text = format!("{ROOM}\n[[obstacles]]\nclass = \"box\"\nposition = [2.0, 0.1]\nsize_m = [0.4, 0.3, 0.3]\n");
    let w = world(&text);
    let mut r = Renderer::new(gpu(), &w).expect("renderer");
    let k = CameraIntrinsics::from_hfov(320, 240, 1.0);
    let v = view(k, Pose2::new(0.0, 0.0, 0.0), 0.5, 0.0, -0.1);
    let f = r.render(&v).expect("render");
    let id = w.obstacles[0].instance;
    let b = f.boxes.iter().find(|b| b.instance == id).expect("box visible");
    let camera_from_world: Affine3A = v.world_from_camera.inverse();
    let (mut lo, mut hi) = (glam::Vec2::splat(f32::INFINITY), glam::Vec2::splat(f32::NEG_INFINITY));
    for cx in [1.8f32, 2.2] {
        for cy in [-0.05f32, 0.25] {
            for cz in [0.0f32, 0.3] {
                let p = k
                    .project(camera_from_world.transform_point3(Vec3::new(cx, cy, cz)))
                    .expect("in front");
                lo = lo.min(p);
                hi = hi.max(p);
            }
        }
    }
    // A pixel is covered when its centre is inside: first covered = round(lo), last = round(hi) - 1.
    let expect = [lo.x.round(), lo.y.round(), hi.x.round() - 1.0, hi.y.round() - 1.0];
    let got = [b.x_min as f32, b.y_min as f32, b.x_max as f32, b.y_max as f32];
    for (g, e) in got.iter().zip(expect) {
        assert!((g - e).abs() <= 1.0, "box {got:?} vs projected {expect:?}");
    }
    assert_eq!(b.class, SemanticClass::Box);
    assert!(!b.truncated);
}

#[test]
fn instance_map_boxes_and_semantic_map_agree_with_the_world() {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("worlds/office.toml");
    let w = World::from_file(&p, 3).expect("office");
    let mut r = Renderer::new(gpu(), &w).expect("renderer");
    let k = CameraIntrinsics::from_hfov(320, 240, 1.05);
    for (i, pose) in [
        Pose2::new(2.6, 2.2, 0.0),
        Pose2::new(3.0, 2.5, 2.0),
        Pose2::new(1.0, 1.0, 0.8),
    ]
    .iter()
    .enumerate()
    {
        let f = r.render(&view(k, *pose, 0.3, 0.0, -0.2)).expect("render");
        let (wd, ht) = f.instance.dimensions();
        let mut counts = vec![0u32; w.instances.len()];
        for y in 0..ht {
            for x in 0..wd {
                let id = *f.instance.get(x, y).expect("in image") as usize;
                assert!(id < w.instances.len(), "view {i}: unknown instance {id}");
                counts[id] += 1;
                assert_eq!(
                    f.semantic_class(x, y),
                    Some(w.instances[id].class),
                    "view {i} pixel ({x},{y})"
                );
                if id != 0 {
                    let b = f
                        .boxes
                        .iter()
                        .find(|b| b.instance as usize == id)
                        .expect("every visible id has a box");
                    assert!(x >= b.x_min && x <= b.x_max && y >= b.y_min && y <= b.y_max);
                }
            }
        }
        for b in &f.boxes {
            assert_eq!(
                b.pixel_count, counts[b.instance as usize],
                "view {i}: pixel count of {}",
                b.instance
            );
            assert_eq!(b.class, w.instances[b.instance as usize].class);
        }
        assert!(f.boxes.iter().any(|b| b.class == SemanticClass::Floor));
    }
}

#[test]
fn floor_wall_ceiling_classes_follow_the_geometry() {
    let w = world(ROOM);
    let mut r = Renderer::new(gpu(), &w).expect("renderer");
    let k = CameraIntrinsics::from_hfov(160, 120, 1.2);
    let v = view(k, Pose2::new(0.0, 0.0, 0.0), 1.2, 0.0, 0.0);
    let f = r.render(&v).expect("render");
    let eye = Vec3::from(v.world_from_camera.translation);
    let mut mismatches = 0;
    for y in 0..120u32 {
        for x in 0..160u32 {
            let d = v
                .world_from_camera
                .transform_vector3(k.ray(x as f32 + 0.5, y as f32 + 0.5));
            let t_wall = (3.0 - eye.x) / d.x;
            let t_floor = if d.z < 0.0 { -eye.z / d.z } else { f32::INFINITY };
            let t_ceil = if d.z > 0.0 { (2.5 - eye.z) / d.z } else { f32::INFINITY };
            let expected = if t_floor < t_wall {
                SemanticClass::Floor
            } else if t_ceil < t_wall {
                SemanticClass::Ceiling
            } else {
                SemanticClass::Wall
            };
            if f.semantic_class(x, y) != Some(expected) {
                mismatches += 1;
            }
        }
    }
    // Only pixels straddling the wall/floor and wall/ceiling lines may differ.
    assert!(mismatches <= 2 * 160, "{mismatches} pixels disagree with the geometry");
}

#[test]
fn rendering_is_bit_identical_across_repeats() {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("worlds/office.toml");
    let w = World::from_file(&p, 1).expect("office");
    let mut r = Renderer::new(gpu(), &w).expect("renderer");
    let k = CameraIntrinsics::from_hfov(320, 240, 1.05);
    let v = view(k, Pose2::new(2.6, 2.2, 0.4), 0.3, 0.0, -0.2);
    let a = r.render(&v).expect("render");
    let _other = r
        .render(&view(k, Pose2::new(1.0, 1.0, 2.0), 0.3, 0.0, 0.0))
        .expect("render");
    let b = r.render(&v).expect("render");
    assert_eq!(a.rgb, b.rgb);
    assert_eq!(a.instance, b.instance);
    let bits = |d: &navigator::DepthImage| d.pixels().iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(&a.depth), bits(&b.depth));
    // A second renderer on the same world gives the same image.
    let mut r2 = Renderer::new(gpu(), &w).expect("renderer");
    assert_eq!(r2.render(&v).expect("render").rgb, a.rgb);
}

#[test]
fn flat_shading_changes_only_the_colour_image() {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("worlds/office.toml");
    let w = World::from_file(&p, 1).expect("office");
    let mut r = Renderer::new(gpu(), &w).expect("renderer");
    let k = CameraIntrinsics::from_hfov(320, 240, 1.05);
    let v = view(k, Pose2::new(2.6, 2.2, 0.4), 0.3, 0.0, -0.2);
    let textured = r.render(&v).expect("render");
    let mut flat = RenderedFrame::default();
    r.render_shaded_into(&v, Shading::Flat, &mut flat).expect("render");
    let bits = |d: &navigator::DepthImage| d.pixels().iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(&flat.depth), bits(&textured.depth));
    assert_eq!(flat.instance, textured.instance);
    assert_eq!(flat.semantic, textured.semantic);
    assert_eq!(flat.boxes, textured.boxes);
    // Untextured: neighbouring pixels of one surface differ only by the smooth
    // lighting, where the procedural materials vary from pixel to pixel.
    let roughness = |img: &navigator::RgbImage| {
        let (w, h) = img.dimensions();
        let (mut sum, mut n) = (0.0f64, 0usize);
        for y in 0..h {
            for x in 1..w {
                let (a, b) = (img.get(x - 1, y).expect("px"), img.get(x, y).expect("px"));
                if flat.instance.get(x - 1, y) == flat.instance.get(x, y) {
                    sum += (0..3).map(|c| f64::from(a[c].abs_diff(b[c]))).sum::<f64>();
                    n += 1;
                }
            }
        }
        sum / n.max(1) as f64
    };
    let (r_flat, r_textured) = (roughness(&flat.rgb), roughness(&textured.rgb));
    assert!(
        r_flat * 4.0 < r_textured,
        "pixel-to-pixel change flat {r_flat:.2} vs textured {r_textured:.2}"
    );
    // The same lighting: mean brightness within a few levels.
    let mean = |img: &navigator::RgbImage| {
        img.pixels()
            .iter()
            .map(|p| f64::from(p[0]) + f64::from(p[1]) + f64::from(p[2]))
            .sum::<f64>()
            / (3.0 * img.pixels().len() as f64)
    };
    let (m_flat, m_textured) = (mean(&flat.rgb), mean(&textured.rgb));
    assert!(
        (m_flat - m_textured).abs() < 12.0,
        "mean level flat {m_flat:.1} vs textured {m_textured:.1}"
    );
    // Rendering flat in between leaves the next textured frame unchanged.
    assert_eq!(r.render(&v).expect("render").rgb, textured.rgb);
}

#[test]
fn collected_litter_disappears_from_the_frame() {
    let text = format!("{ROOM}\n[[litter]]\nclass = \"paper\"\nposition = [1.0, 0.0]\n");
    let w = world(&text);
    let mut r = Renderer::new(gpu(), &w).expect("renderer");
    let k = CameraIntrinsics::from_hfov(160, 120, 1.0);
    let v = view(k, Pose2::new(0.0, 0.0, 0.0), 0.3, 0.0, -0.3);
    let id = w.litter[0].instance;
    assert!(r.render(&v).expect("render").boxes.iter().any(|b| b.instance == id));
    r.set_litter_visible(id, false);
    assert!(!r.render(&v).expect("render").boxes.iter().any(|b| b.instance == id));
}

// ---- golden images ----

fn golden_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/golden")
}

/// Compares against `tests/data/golden/{name}.png`: mean absolute error at most
/// 1.5 levels and 99th-percentile error at most 24 levels (of 255). On failure
/// writes `{name}-actual.png` and `{name}-difference.png` under
/// `target/golden-failures/`. `GOLDEN_UPDATE=1` (re)writes the reference.
fn check_golden(name: &str, img: &navigator::RgbImage) {
    let reference = golden_dir().join(format!("{name}.png"));
    if std::env::var("GOLDEN_UPDATE").is_ok_and(|v| v == "1") {
        sim::dump::save_rgb(&reference, img).expect("write reference");
        eprintln!("wrote golden reference {}", reference.display());
        return;
    }
    let expected = sim::dump::load_rgb(&reference)
        .unwrap_or_else(|e| panic!("{e}; run with GOLDEN_UPDATE=1 to create the reference"));
    assert_eq!(expected.dimensions(), img.dimensions(), "{name}: size differs");
    let mut errors: Vec<u8> = Vec::with_capacity(img.pixels().len());
    let mut diff = img.clone();
    for ((a, b), d) in img.pixels().iter().zip(expected.pixels()).zip(diff.pixels_mut()) {
        let e = (0..3).map(|k| a[k].abs_diff(b[k])).max().unwrap_or(0);
        errors.push(e);
        *d = [e.saturating_mul(4), e.saturating_mul(4), e.saturating_mul(4)];
    }
    let mean = errors.iter().map(|e| f64::from(*e)).sum::<f64>() / errors.len() as f64;
    let mut sorted = errors.clone();
    sorted.sort_unstable();
    let p99 = sorted[(sorted.len() * 99) / 100];
    if mean > 1.5 || p99 > 24 {
        let out = Path::new(env!("CARGO_MANIFEST_DIR")).join("target/golden-failures");
        let _ = sim::dump::save_rgb(&out.join(format!("{name}-actual.png")), img);
        let _ = sim::dump::save_rgb(&out.join(format!("{name}-difference.png")), &diff);
        panic!("{name}: mean error {mean:.2}, p99 {p99}; see {}", out.display());
    }
}

fn shipped_view(world: &str, robot: &str, pose: Pose2, pan: f32, tilt: f32) -> navigator::RgbImage {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("worlds").join(world);
    let w = World::from_file(&p, 5).expect("world");
    let spec = sim::robot::RobotSpec::builtin(robot).expect("robot").expect("valid");
    let mut r = Renderer::new(gpu(), &w).expect("renderer");
    let v = CameraView {
        intrinsics: spec.camera.intrinsics(320, 240),
        world_from_camera: sim::sensor::world_from_robot(&pose) * spec.camera.robot_from_camera(pan, tilt),
    };
    r.render(&v).expect("render").rgb
}

#[test]
fn golden_office_turtlebot() {
    check_golden(
        "office_turtlebot",
        &shipped_view("office.toml", "turtlebot2", Pose2::new(2.6, 2.2, 0.3), 0.0, -0.21),
    );
}

#[test]
fn golden_wall_door_hsr() {
    check_golden(
        "wall_door_hsr",
        &shipped_view("wall_door.toml", "hsr", Pose2::new(0.35, 0.415, 0.0), -0.35, -0.5),
    );
}

#[test]
fn golden_corridor_fixtures() {
    check_golden(
        "corridor_fixtures",
        &shipped_view("corridor_long.toml", "hsr", Pose2::new(2.4, 0.9, -0.9), 0.0, -0.25),
    );
}
