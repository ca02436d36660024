//! Pictures of a run: the top-down map and the D_L plot.

use navigator::image::RgbImage;
use navigator::wallfollow::Side;

use crate::draw::{self, Canvas, Rgb};
use crate::physics::{CollisionEvent, LitterState};
use crate::scenario::report::{AlertRecord, BlockCause, EventRecord, MissReason, TrajectorySample, WallFollowReport};
use crate::world::World;
use crate::world::geom2::Footprint;

struct MapFrame {
    lo: glam::Vec2,
    ppm: f32,
    margin: f32,
    height: f32,
}

impl MapFrame {
    fn px(&self, x: f32, y: f32) -> (f32, f32) {
        (
            self.margin + (x - self.lo.x) * self.ppm,
            self.height - self.margin - (y - self.lo.y) * self.ppm,
        )
    }
}

impl MapFrame {
    /// The world's bounds on a white page at up to 220 px/m, with a strip of
    /// `legend_px` below the map.
    fn page(world: &World, legend_px: f32) -> (Self, RgbImage) {
        let (lo, hi) = world.bounds();
        let size = hi - lo;
        let ppm = (1400.0 / size.x).min(900.0 / size.y).clamp(20.0, 220.0);
        let margin = 30.0;
        let w = (size.x * ppm + 2.0 * margin) as u32;
        let height = size.y * ppm + 2.0 * margin;
        let img = RgbImage::filled(w.max(420), (height + legend_px) as u32, [255, 255, 255]);
        (
            Self {
                lo,
                ppm,
                margin,
                height,
            },
            img,
        )
    }
}

/// A row of colour swatches with labels from `(x, y)`.
fn legend<S: AsRef<str>>(c: &mut Canvas<'_>, mut x: f32, y: f32, items: impl IntoIterator<Item = (Rgb, S)>) {
    for (col, label) in items {
        c.fill_rect(x as i32, y as i32 + 4, x as i32 + 14, y as i32 + 14, col, 1.0);
        x += 18.0;
        x += c.text(x, y, 13.0, draw::BLACK, label.as_ref()) + 14.0;
    }
}

/// Where a phantom obstacle point blocked a way (a plus).
const PHANTOM: Rgb = [0, 170, 190];

/// A missed item's colour on the map: red when the navigator had detected
/// it, violet when the camera showed it but the detector never reported it,
/// brown when it never came into view.
fn miss_colour(reason: Option<MissReason>) -> Rgb {
    match reason {
        None | Some(MissReason::NotCollected) => draw::RED,
        Some(MissReason::NeverDetected) => [150, 70, 220],
        Some(MissReason::NeverInView) => [120, 80, 40],
    }
}

fn lighten(c: [f32; 3], k: f32) -> Rgb {
    c.map(|v| ((v + (1.0 - v) * k).clamp(0.0, 1.0) * 255.0) as u8)
}

/// Top-down map: floors, walls, fixtures, obstacles, litter (collected, or
/// missed and why), the true path and the odometry path, start and end,
/// collisions, alerts, and where phantom obstacle points blocked a way.
pub fn map(
    world: &World,
    trajectory: &[TrajectorySample],
    litter: &[LitterState],
    reachable: &[bool],
    missed: &[Option<MissReason>],
    collisions: &[CollisionEvent],
    alerts: &[AlertRecord],
    events: &[EventRecord],
    side: Option<Side>,
) -> RgbImage {
    let (f, mut img) = MapFrame::page(world, 64.0);
    let (lo, hi) = world.bounds();
    let (ppm, margin, h_map) = (f.ppm, f.margin, f.height);
    let mut c = Canvas::new(&mut img);
    for fl in &world.floors {
        let pts: Vec<(f32, f32)> = fl.polygon.iter().map(|p| f.px(p.x, p.y)).collect();
        c.fill_polygon(&pts, lighten(world.materials[fl.material].color, 0.6), 1.0);
    }
    // 1 m grid.
    let mut gx = lo.x.ceil();
    while gx <= hi.x {
        let (x, _) = f.px(gx, 0.0);
        c.line(x, f.px(0.0, hi.y).1, x, f.px(0.0, lo.y).1, [225, 225, 225], 1.0);
        gx += 1.0;
    }
    let mut gy = lo.y.ceil();
    while gy <= hi.y {
        let (_, y) = f.px(0.0, gy);
        c.line(f.px(lo.x, 0.0).0, y, f.px(hi.x, 0.0).0, y, [225, 225, 225], 1.0);
        gy += 1.0;
    }
    let poly = |fp: &Footprint| -> Vec<(f32, f32)> {
        match fp {
            Footprint::Rect(r) => r.corners().iter().map(|p| f.px(p.x, p.y)).collect(),
            Footprint::Circle { center, radius } => (0..24)
                .map(|k| {
                    let a = k as f32 / 24.0 * std::f32::consts::TAU;
                    f.px(center.x + radius * a.cos(), center.y + radius * a.sin())
                })
                .collect(),
        }
    };
    for wl in &world.walls {
        for r in wl.piece_rects() {
            c.fill_polygon(&poly(&Footprint::Rect(r)), [70, 70, 75], 1.0);
        }
    }
    for o in &world.obstacles {
        let col = o.class.semantic().palette_rgb();
        let pts = poly(&o.footprint());
        c.fill_polygon(&pts, col, 0.55);
        c.polyline(&[pts.clone(), vec![pts[0]]].concat(), col, 1.5);
    }
    for fx in &world.fixtures {
        let mut r = fx.footprint();
        r.half_extents.y = r.half_extents.y.max(1.5 / ppm);
        let col = fx.class.semantic().palette_rgb();
        c.fill_polygon(&poly(&Footprint::Rect(r)), col, 1.0);
    }
    // Paths.
    let truth: Vec<(f32, f32)> = trajectory
        .iter()
        .map(|s| f.px(s.truth.x_m as f32, s.truth.y_m as f32))
        .collect();
    let odom: Vec<(f32, f32)> = trajectory
        .iter()
        .map(|s| f.px(s.odom_in_world.x_m as f32, s.odom_in_world.y_m as f32))
        .collect();
    c.polyline(&odom, draw::ORANGE, 1.5);
    c.polyline(&truth, draw::BLUE, 2.0);
    let miss_of = |i: usize| missed.get(i).copied().flatten();
    for (i, (l, reach)) in litter
        .iter()
        .zip(reachable.iter().chain(std::iter::repeat(&false)))
        .enumerate()
    {
        let (x, y) = f.px(l.x_m, l.y_m);
        match (l.collected_at_secs, reach) {
            (Some(_), _) => c.disc(x, y, 4.5, draw::GREEN),
            (None, true) => c.disc(x, y, 4.5, miss_colour(miss_of(i))),
            (None, false) => {
                c.line(x - 4.0, y - 4.0, x + 4.0, y + 4.0, draw::GREY, 2.0);
                c.line(x - 4.0, y + 4.0, x + 4.0, y - 4.0, draw::GREY, 2.0);
            }
        }
    }
    let at_time = |t: f64| {
        trajectory
            .iter()
            .min_by(|a, b| (a.time_secs - t).abs().total_cmp(&(b.time_secs - t).abs()))
    };
    for col in collisions {
        if let Some(s) = at_time(col.time_secs) {
            let (x, y) = f.px(s.truth.x_m as f32, s.truth.y_m as f32);
            c.line(x - 7.0, y - 7.0, x + 7.0, y + 7.0, draw::RED, 3.0);
            c.line(x - 7.0, y + 7.0, x + 7.0, y - 7.0, draw::RED, 3.0);
        }
    }
    // Where phantom obstacle points blocked a way.
    let phantoms: Vec<[f64; 2]> = events
        .iter()
        .filter(|e| e.blocked_by == Some(BlockCause::Phantom))
        .filter_map(|e| e.obstacle_world)
        .collect();
    for p in &phantoms {
        let (x, y) = f.px(p[0] as f32, p[1] as f32);
        c.line(x - 3.5, y, x + 3.5, y, PHANTOM, 2.0);
        c.line(x, y - 3.5, x, y + 3.5, PHANTOM, 2.0);
    }
    for a in alerts {
        if let Some(s) = at_time(a.time_secs) {
            let (x, y) = f.px(s.truth.x_m as f32, s.truth.y_m as f32);
            c.fill_polygon(
                &[(x, y - 8.0), (x - 6.0, y + 4.0), (x + 6.0, y + 4.0)],
                draw::MAGENTA,
                1.0,
            );
        }
    }
    if let (Some(first), Some(last)) = (trajectory.first(), trajectory.last()) {
        let (x, y) = f.px(first.truth.x_m as f32, first.truth.y_m as f32);
        c.disc(x, y, 6.0, [0, 160, 0]);
        let yaw = first.truth.yaw_rad as f32;
        c.line(x, y, x + 14.0 * yaw.cos(), y - 14.0 * yaw.sin(), [0, 160, 0], 2.5);
        let (x, y) = f.px(last.truth.x_m as f32, last.truth.y_m as f32);
        c.disc(x, y, 6.0, [200, 0, 0]);
    }
    // Scale bar and legend.
    let (sx, sy) = (margin, h_map - 10.0);
    c.line(sx, sy, sx + ppm, sy, draw::BLACK, 2.0);
    c.text(sx + ppm + 4.0, sy - 8.0, 12.0, draw::BLACK, "1 m");
    let ly = h_map + 6.0;
    let items: Vec<(Rgb, String)> = {
        let mut v = vec![
            (draw::BLUE, "true path".to_string()),
            (draw::ORANGE, "odometry".to_string()),
        ];
        if !litter.is_empty() {
            v.push((draw::GREEN, "litter collected".into()));
            let reasons: Vec<Option<MissReason>> = (0..litter.len())
                .filter(|i| litter[*i].collected_at_secs.is_none() && reachable.get(*i) == Some(&true))
                .map(miss_of)
                .collect();
            for (reason, label) in [
                (None, "litter missed"),
                (Some(MissReason::NotCollected), "missed: detected"),
                (Some(MissReason::NeverDetected), "missed: never detected"),
                (Some(MissReason::NeverInView), "missed: never in view"),
            ] {
                if reasons.contains(&reason) {
                    v.push((miss_colour(reason), label.into()));
                }
            }
            v.push((draw::GREY, "unreachable".into()));
        }
        if !alerts.is_empty() {
            v.push((draw::MAGENTA, "alert".into()));
        }
        if !phantoms.is_empty() {
            v.push((PHANTOM, format!("phantom block x{}", phantoms.len())));
        }
        if !collisions.is_empty() {
            v.push((draw::RED, format!("collision x{}", collisions.len())));
        }
        v
    };
    legend(&mut c, 10.0, ly, items);
    let title = match side {
        Some(s) => format!("{} - wall following ({:?} wall)", world.name, s),
        None => format!("{} - sweep", world.name),
    };
    c.text(10.0, ly + 24.0, 14.0, draw::BLACK, &title);
    img
}

/// The navigator's own map of a sweep, drawn over the world's walls: cells
/// it believes occupied (dark red) or floor (green), its path to the current
/// frontier (magenta) and the frontier, all mapped from the odometry frame
/// with `world_from_odom` (drift shows as a misfit against the walls).
pub fn nav_map(
    world: &World,
    grid: &navigator::telemetry::MapSnapshot,
    summary: &navigator::telemetry::RunSummary,
    world_from_odom: &navigator::Pose2,
    trajectory: &[TrajectorySample],
) -> RgbImage {
    let (f, mut img) = MapFrame::page(world, 40.0);
    let mut c = Canvas::new(&mut img);
    let cell = grid.cell_m;
    let ((x0, y0), gw, gh) = grid.bounds();
    let to_world = |p: [f64; 2]| {
        let q = world_from_odom.transform_point(p);
        f.px(q[0] as f32, q[1] as f32)
    };
    for j in 0..gh as i32 {
        for i in 0..gw as i32 {
            let k = (x0 + i, y0 + j);
            let Some(occupied) = grid.occupied(k) else {
                continue;
            };
            let (ax, ay) = (f64::from(k.0) * cell, f64::from(k.1) * cell);
            let quad = [
                to_world([ax, ay]),
                to_world([ax + cell, ay]),
                to_world([ax + cell, ay + cell]),
                to_world([ax, ay + cell]),
            ];
            let col = if occupied { [150, 20, 20] } else { [150, 215, 150] };
            c.fill_polygon(&quad, col, 1.0);
        }
    }
    for wl in &world.walls {
        for r in wl.piece_rects() {
            let pts: Vec<(f32, f32)> = r.corners().iter().map(|p| f.px(p.x, p.y)).collect();
            c.polyline(&[pts.clone(), vec![pts[0]]].concat(), [90, 90, 95], 1.0);
        }
    }
    let truth: Vec<(f32, f32)> = trajectory
        .iter()
        .map(|s| f.px(s.truth.x_m as f32, s.truth.y_m as f32))
        .collect();
    c.polyline(&truth, draw::BLUE, 1.0);
    let path: Vec<(f32, f32)> = summary.path_odom.iter().map(|p| to_world(*p)).collect();
    c.polyline(&path, draw::MAGENTA, 2.5);
    if let Some(p) = summary.frontier_odom {
        let (x, y) = to_world(p);
        c.disc(x, y, 6.0, draw::MAGENTA);
    }
    if let Some(last) = trajectory.last() {
        let (x, y) = f.px(last.truth.x_m as f32, last.truth.y_m as f32);
        c.disc(x, y, 6.0, [200, 0, 0]);
    }
    legend(
        &mut c,
        10.0,
        f.height + 6.0,
        [
            ([150, 215, 150], "floor (navigator map)"),
            ([150, 20, 20], "occupied"),
            (draw::MAGENTA, "path to frontier"),
            (draw::BLUE, "true path"),
        ],
    );
    img
}

struct Axes {
    x0: f32,
    y0: f32,
    x1: f32,
    y1: f32,
    t_max: f64,
    v_max: f64,
}

impl Axes {
    fn px(&self, t: f64, v: f64) -> (f32, f32) {
        (
            self.x0 + ((t / self.t_max) as f32) * (self.x1 - self.x0),
            self.y1 - ((v / self.v_max) as f32) * (self.y1 - self.y0),
        )
    }
}

pub(crate) fn nice_step(range: f64, target_ticks: f64) -> f64 {
    let raw = range / target_ticks;
    let mag = 10f64.powf(raw.log10().floor());
    let n = raw / mag;
    mag * if n < 1.5 {
        1.0
    } else if n < 3.5 {
        2.0
    } else if n < 7.5 {
        5.0
    } else {
        10.0
    }
}

/// D_L and the measured lateral distance over time, with alert markers
/// (after Figure 21 of the wall-following paper).
pub fn dl_plot(wf: &WallFollowReport, alerts: &[AlertRecord]) -> RgbImage {
    let (w, h) = (960u32, 440u32);
    let mut img = RgbImage::filled(w, h, [255, 255, 255]);
    let t_max = wf.trace.last().map(|s| s.time_secs).unwrap_or(1.0).max(1.0);
    let v_max = wf
        .trace
        .iter()
        .flat_map(|s| [s.desired_m, s.true_m, s.estimated_m])
        .flatten()
        .fold(wf.nominal_offset_m, f64::max)
        .min(1.5)
        * 1.25;
    let ax = Axes {
        x0: 70.0,
        y0: 40.0,
        x1: w as f32 - 20.0,
        y1: h as f32 - 60.0,
        t_max,
        v_max,
    };
    let mut c = Canvas::new(&mut img);
    // Non-straight stretches shaded.
    for win in wf.trace.windows(2) {
        if !win[0].straight {
            let (xa, _) = ax.px(win[0].time_secs, 0.0);
            let (xb, _) = ax.px(win[1].time_secs, 0.0);
            c.fill_rect(
                xa as i32,
                ax.y0 as i32,
                xb.ceil() as i32,
                ax.y1 as i32,
                [238, 238, 238],
                1.0,
            );
        }
    }
    // Grid and ticks.
    let ts = nice_step(t_max, 10.0);
    let mut t = 0.0;
    while t <= t_max + 1e-9 {
        let (x, _) = ax.px(t, 0.0);
        c.line(x, ax.y0, x, ax.y1, [220, 220, 220], 1.0);
        c.text(x - 10.0, ax.y1 + 6.0, 12.0, draw::BLACK, &format!("{t:.0}"));
        t += ts;
    }
    let vs = nice_step(v_max, 6.0);
    let mut v = 0.0;
    while v <= v_max + 1e-9 {
        let (_, y) = ax.px(0.0, v);
        c.line(ax.x0, y, ax.x1, y, [220, 220, 220], 1.0);
        c.text(ax.x0 - 46.0, y - 7.0, 12.0, draw::BLACK, &format!("{:.2}", v));
        v += vs;
    }
    c.line(ax.x0, ax.y1, ax.x1, ax.y1, draw::BLACK, 1.5);
    c.line(ax.x0, ax.y0, ax.x0, ax.y1, draw::BLACK, 1.5);
    let series = |f: &dyn Fn(&crate::scenario::report::OffsetSample) -> Option<f64>| -> Vec<Vec<(f32, f32)>> {
        let mut out = vec![Vec::new()];
        for s in &wf.trace {
            match f(s) {
                Some(v) => out.last_mut().map(|l| l.push(ax.px(s.time_secs, v))).unwrap_or(()),
                None => {
                    if out.last().is_some_and(|l| !l.is_empty()) {
                        out.push(Vec::new());
                    }
                }
            }
        }
        out
    };
    for seg in series(&|s| s.estimated_m) {
        c.polyline(&seg, [60, 170, 60], 1.2);
    }
    for seg in series(&|s| s.true_m) {
        c.polyline(&seg, draw::BLUE, 2.0);
    }
    for seg in series(&|s| s.desired_m) {
        c.polyline(&seg, draw::ORANGE, 2.0);
    }
    for (i, a) in alerts.iter().enumerate() {
        let (x, _) = ax.px(a.time_secs, 0.0);
        c.line(x, ax.y0, x, ax.y1, draw::MAGENTA, 1.5);
        c.label(
            x + 3.0,
            ax.y0 + 2.0 + 14.0 * (i % 4) as f32,
            11.0,
            draw::MAGENTA,
            &format!("{} ({})", a.class, a.kind.replace('_', " ")),
        );
    }
    c.text(
        ax.x0,
        10.0,
        15.0,
        draw::BLACK,
        "D_L (orange), true gap to the wall (blue), camera estimate (green)  [m]",
    );
    c.text(
        0.5 * (ax.x0 + ax.x1) - 40.0,
        h as f32 - 26.0,
        13.0,
        draw::BLACK,
        "time [s]",
    );
    c.text(
        ax.x0 + 4.0,
        h as f32 - 26.0,
        11.0,
        draw::GREY,
        "shaded: near obstacles or corners (not scored)",
    );
    img
}
