//! Annotated frame dumps: what the navigator perceived and decided, drawn
//! over the camera image, beside the depth it planned with.

use glam::Vec3;
use navigator::Frame;
use navigator::image::RgbImage;
use navigator::navigator::DebugRecord;
use navigator::perception::SegClass;
use navigator::sweep::SweepEvent;

use crate::draw::{self, Canvas};
use crate::render::RenderedFrame;

/// `[annotated camera image | depth]` with a header line.
pub fn annotate(frame: &Frame, dbg: &DebugRecord, _truth: &RenderedFrame, time_secs: f64) -> RgbImage {
    let (w, h) = frame.rgb.dimensions();
    let font = (h as f32 / 16.0).clamp(9.0, 18.0);
    let header = (font * 1.5) as u32;
    let mut out = RgbImage::filled(2 * w, h + header, [20, 20, 24]);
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
            let dist = fd.free_distance_m.clamp(0.3, 2.5);
            let tip = Vec3::new(dist * fd.bearing_rad.cos(), dist * fd.bearing_rad.sin(), 0.0);
            let base = Vec3::new(0.5, 0.0, 0.0);
            if let (Some(a), Some(b)) = (cam.project_robot_point(base), cam.project_robot_point(tip)) {
                c.line(a.x, a.y.min(h as f32 - 2.0), b.x, b.y, draw::CYAN, 3.0);
                c.disc(b.x, b.y, 4.0, draw::CYAN);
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
    for y in 0..h {
        let dst = (y + header) as usize * 2 * w as usize;
        let row = &mut out.pixels_mut()[dst..dst + 2 * w as usize];
        row[..w as usize].copy_from_slice(left.row(y));
        if depth.same_size(&frame.rgb) {
            row[w as usize..].copy_from_slice(depth.row(y));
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
