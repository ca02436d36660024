//! Annotated frame dumps: what the navigator perceived and decided, drawn
//! over the camera image, beside the depth it planned with and a top-down
//! view of its obstacle memory over the true solid footprints.

use glam::{Vec2, Vec3};
use navigator::Frame;
use navigator::freespace::FreeSpacePlanner;
use navigator::geometry::Pose2;
use navigator::image::RgbImage;
use navigator::navigator::DebugRecord;
use navigator::perception::SegClass;
use navigator::sweep::SweepEvent;

use crate::draw::{self, Canvas};
use crate::render::RenderedFrame;
use crate::world::geom2::Footprint;

/// What the top-down memory panel draws: the navigator's obstacle memory
/// (odometry frame, drawn with the odometry pose) over the world's solid
/// footprints (drawn with the true pose), both in the robot frame.
#[derive(Debug)]
pub struct MemoryView<'a> {
    pub free: &'a FreeSpacePlanner,
    pub world_from_robot: Pose2,
    pub footprints: &'a [Footprint],
}

/// `[annotated camera image | depth | obstacle memory]` with a header line
/// (the memory panel only with `memory`).
pub fn annotate(
    frame: &Frame,
    dbg: &DebugRecord,
    _truth: &RenderedFrame,
    time_secs: f64,
    memory: Option<&MemoryView>,
) -> RgbImage {
    let (w, h) = frame.rgb.dimensions();
    let font = (h as f32 / 16.0).clamp(9.0, 18.0);
    let header = (font * 1.5) as u32;
    let panels = if memory.is_some() { 3 } else { 2 };
    let mut out = RgbImage::filled(panels * w, h + header, [20, 20, 24]);
    let mut left = frame.rgb.clone();
    {
        let mut c = Canvas::new(&mut left);
        if let Some(seg) = &dbg.segmentation
            && seg.same_size(&frame.rgb)
        {
            for (i, s) in seg.pixels().iter().enumerate() {
                let (x, y) = ((i as u32 % w) as i32, (i as u32 / w) as i32);
                match s {
                    SegClass::Wall => c.blend(x, y, [60, 110, 255], 0.3),
                    SegClass::Floor => c.blend(x, y, [60, 220, 90], 0.3),
                    SegClass::Other => c.blend(x, y, [255, 70, 70], 0.2),
                }
            }
        }
        if let Some(sp) = &dbg.superpixels {
            let f = dbg.superpixel_scale.max(1);
            let chosen = dbg.free_direction.map(|f| f.superpixel);
            let label = |x: u32, y: u32| sp.labels.get(x / f, y / f).copied();
            for y in 0..h {
                for x in 0..w {
                    let Some(l) = label(x, y) else {
                        continue;
                    };
                    if Some(l) == chosen {
                        c.blend(x as i32, y as i32, [0, 230, 255], 0.35);
                    }
                    let edge = (x + 1 < w && label(x + 1, y) != Some(l)) || (y + 1 < h && label(x, y + 1) != Some(l));
                    if edge {
                        c.blend(x as i32, y as i32, [255, 255, 255], 0.55);
                    }
                }
            }
        }
        for d in &dbg.litter {
            let b = d.bbox;
            c.rect(b.x_min, b.y_min, b.x_max, b.y_max, draw::YELLOW, 1.5);
            c.label(
                b.x_min,
                (b.y_min - font * 1.2).max(0.0),
                font * 0.8,
                draw::YELLOW,
                d.class.name(),
            );
        }
        for d in &dbg.wall_objects {
            let b = d.bbox;
            c.rect(b.x_min, b.y_min, b.x_max, b.y_max, draw::ORANGE, 1.5);
            c.label(
                b.x_min,
                (b.y_min - font * 1.2).max(0.0),
                font * 0.8,
                draw::ORANGE,
                d.class.name(),
            );
        }
        let cam = frame.camera();
        if let Some(fd) = dbg.free_direction {
            if let Some((a, b)) = free_direction_px(&cam, &fd) {
                c.line(a[0], a[1].min(h as f32 - 2.0), b[0], b[1], draw::CYAN, 3.0);
                c.disc(b[0], b[1], 4.0, draw::CYAN);
            } else {
                // Direction only: an arrow from the bottom centre.
                let u = cam.intrinsics.cx_px - cam.intrinsics.fx_px * fd.bearing_rad.tan();
                c.line(0.5 * w as f32, h as f32 - 2.0, u, 0.6 * h as f32, draw::CYAN, 3.0);
            }
        }
        // What ended the corridor when the way was judged blocked this frame:
        // a cross on its floor point, kept inside the image when the point
        // lies outside the view (below it, near the bumper).
        let robot_from_odom = dbg.odometry.odom_from_robot.inverse();
        for e in &dbg.sweep_events {
            if let SweepEvent::PathBlocked {
                obstacle_odom: Some(q),
                free_m,
                ..
            } = e
            {
                let r = robot_from_odom.transform_point(*q);
                if let Some(p) = cam.project_robot_point(Vec3::new(r[0] as f32, r[1] as f32, 0.0)) {
                    let s = 6.0;
                    // `max` then `min`, not `clamp`: no panic on a tiny image.
                    let x = p.x.max(s).min(w as f32 - s);
                    let y = p.y.max(s).min(h as f32 - s);
                    c.line(x - s, y - s, x + s, y + s, draw::RED, 2.5);
                    c.line(x - s, y + s, x + s, y - s, draw::RED, 2.5);
                    let text = format!("blocked {free_m:.2} m");
                    c.label(
                        (x + s).min(w as f32 - 6.0 * font),
                        (y - 2.5 * s).max(0.0),
                        font * 0.8,
                        draw::RED,
                        &text,
                    );
                }
            }
        }
        if let Some(f) = &dbg.follow {
            if let Some(l) = f.line {
                c.line(
                    l.image_p0[0],
                    l.image_p0[1],
                    l.image_p1[0],
                    l.image_p1[1],
                    draw::YELLOW,
                    3.0,
                );
            }
            if let Some(g) = f.goal_point_robot
                && let Some(p) = cam.project_robot_point(Vec3::new(g[0] as f32, g[1] as f32, 0.0))
            {
                c.disc(p.x, p.y, 5.0, draw::MAGENTA);
            }
            let text = format!(
                "D_L {:.2} m  gap {}",
                f.desired_offset_m,
                f.measured_offset_m
                    .map(|m| format!("{m:.3} m"))
                    .unwrap_or_else(|| "?".into())
            );
            c.label(2.0, h as f32 - font * 1.3, font * 0.85, draw::WHITE, &text);
        }
    }
    let depth = crate::dump::depth_false_color(&dbg.depth, 5.0);
    let top = memory.map(|m| memory_panel(frame, dbg, m, w, h, font));
    let ow = (panels * w) as usize;
    for y in 0..h {
        let dst = (y + header) as usize * ow;
        let row = &mut out.pixels_mut()[dst..dst + ow];
        row[..w as usize].copy_from_slice(left.row(y));
        if depth.same_size(&frame.rgb) {
            row[w as usize..2 * w as usize].copy_from_slice(depth.row(y));
        }
        if let Some(t) = &top {
            row[2 * w as usize..].copy_from_slice(t.row(y));
        }
    }
    let mut c = Canvas::new(&mut out);
    let cmd = format!(
        "t {:.1} s  #{}  {}  front {:.2} m{}",
        time_secs,
        dbg.seq,
        dbg.state,
        dbg.front_clearance_m,
        dbg.safety_limited_mps
            .map(|v| format!("  safety cap {v:.2} m/s"))
            .unwrap_or_default()
    );
    c.text(4.0, 2.0, font, draw::WHITE, &cmd);
    c.text(
        w as f32 + 4.0,
        header as f32 + 2.0,
        font * 0.8,
        draw::WHITE,
        "depth (0-5 m)",
    );
    out
}

/// The robot frame from above, forward up: 1.6 m ahead to 0.4 m behind.
/// Red outlines: the world's solid footprints below the robot's height
/// (true pose; a chair leg at least a dot); the robot's disc and
/// the camera's field of view, with the nearest floor in view (the band
/// below the view lies between it and the body); the obstacle memory:
/// white a depth or floor-edge point, orange a cell a source's hold keeps
/// (a detected foot), brighter when seen this frame.
fn memory_panel(frame: &Frame, dbg: &DebugRecord, m: &MemoryView, w: u32, h: u32, font: f32) -> RgbImage {
    let mut img = RgbImage::filled(w, h, [14, 16, 22]);
    let (ahead_m, behind_m) = (1.6f32, 0.4f32);
    let px_per_m = h as f32 / (ahead_m + behind_m);
    let (cx, cy) = (0.5 * w as f32, ahead_m * px_per_m);
    // Robot frame (x forward, y left) to panel pixels.
    let to_px = |p: Vec2| (cx - p.y * px_per_m, cy - p.x * px_per_m);
    let mut c = Canvas::new(&mut img);
    // A 0.5 m grid.
    for i in -8..=8 {
        let d = 0.5 * i as f32;
        let (x, _) = to_px(Vec2::new(0.0, d));
        c.line(x, 0.0, x, h as f32, [34, 38, 48], 1.0);
        let (_, y) = to_px(Vec2::new(d, 0.0));
        c.line(0.0, y, w as f32, y, [34, 38, 48], 1.0);
    }
    // Truth, through the true pose.
    let robot_from_world = m.world_from_robot.inverse();
    let to_robot = |p: Vec2| {
        let r = robot_from_world.transform_point([f64::from(p.x), f64::from(p.y)]);
        Vec2::new(r[0] as f32, r[1] as f32)
    };
    let reach_m = ahead_m.max(0.5 * w as f32 / px_per_m) + 1.0;
    let truth_color = [235, 80, 80];
    let draw_truth = |c: &mut Canvas, fill: bool| {
        for f in m.footprints {
            match f {
                Footprint::Rect(r) => {
                    if to_robot(r.center).length() > reach_m + r.half_extents.length() {
                        continue;
                    }
                    let mut pts: Vec<(f32, f32)> = r.corners().iter().map(|&q| to_px(to_robot(q))).collect();
                    if fill {
                        c.fill_polygon(&pts, [90, 50, 54], 0.9);
                    } else if r.half_extents.max_element() * px_per_m < 2.0 {
                        let (x, y) = to_px(to_robot(r.center));
                        c.disc(x, y, 2.0, truth_color);
                    } else {
                        pts.push(pts[0]);
                        c.polyline(&pts, truth_color, 1.0);
                    }
                }
                Footprint::Circle { center, radius } => {
                    let q = to_robot(*center);
                    if q.length() > reach_m + radius {
                        continue;
                    }
                    let (x, y) = to_px(q);
                    if fill {
                        c.disc(x, y, (radius * px_per_m).max(2.0), [90, 50, 54]);
                    } else {
                        c.circle(x, y, (radius * px_per_m).max(2.0), truth_color, 1.0);
                    }
                }
            }
        }
    };
    draw_truth(&mut c, true);
    // The camera's field of view, to the panel's top, and the nearest floor in view.
    let cam = frame.camera();
    let k = cam.intrinsics;
    let eye = cam.robot_from_camera.translation;
    let eye_px = to_px(Vec2::new(eye.x, eye.y));
    let mut nearest = Vec::new();
    for i in 0..=16 {
        let u = k.width_px as f32 * i as f32 / 16.0;
        if let Some(p) = cam.floor_point(u.clamp(0.5, k.width_px as f32 - 0.5), k.height_px as f32 - 0.5) {
            nearest.push(to_px(p));
            if i == 0 || i == 16 {
                let d = (p - Vec2::new(eye.x, eye.y)).normalize_or_zero();
                let far = to_px(Vec2::new(eye.x, eye.y) + d * ahead_m);
                c.line(eye_px.0, eye_px.1, far.0, far.1, [70, 90, 110], 1.0);
            }
        }
    }
    c.polyline(&nearest, draw::CYAN, 1.0);
    // The body.
    let body_px = m.free.body_radius_m() * px_per_m;
    c.circle(cx, cy, body_px, draw::WHITE, 1.0);
    c.line(cx, cy, cx, cy - body_px, draw::WHITE, 1.0);
    // The memory, through the odometry pose.
    let robot_from_odom = dbg.odometry.odom_from_robot.inverse();
    for cell in m.free.memory().cells() {
        let r = robot_from_odom.transform_point(cell.point_odom);
        let (x, y) = to_px(Vec2::new(r[0] as f32, r[1] as f32));
        let color = if cell.held { draw::ORANGE } else { [220, 220, 220] };
        let now = (cell.last_secs - dbg.stamp_secs).abs() < 1e-9;
        c.disc(x, y, if now { 2.5 } else { 1.5 }, color);
    }
    // The truth's outlines over the memory.
    draw_truth(&mut c, false);
    c.text(4.0, 2.0, font * 0.8, draw::WHITE, "obstacle memory, 0.5 m grid");
    img
}

/// The chosen free direction as drawn over the image: from the floor 0.5 m
/// ahead to its free distance (0.3-2.5 m) along the bearing; `None` when
/// either end falls outside the view.
pub fn free_direction_px(
    cam: &navigator::CameraModel,
    fd: &navigator::freespace::FreeDirection,
) -> Option<([f32; 2], [f32; 2])> {
    let dist = fd.free_distance_m.clamp(0.3, 2.5);
    let tip = Vec3::new(dist * fd.bearing_rad.cos(), dist * fd.bearing_rad.sin(), 0.0);
    let a = cam.project_robot_point(Vec3::new(0.5, 0.0, 0.0))?;
    let b = cam.project_robot_point(tip)?;
    Some(([a.x, a.y], [b.x, b.y]))
}
