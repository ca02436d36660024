//! Benchmarks behind `sim bench`: rendering, physics, SLIC against
//! scikit-image, one navigator step, and the closed loop. Each prints a table
//! and writes a JSON file; all times are medians over repetitions.

pub mod slic;

use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;
use std::time::Instant;

use anyhow::{Context, Result};
use navigator::{Pose2, WheelCommand};
use serde::Serialize;

use crate::physics::{PhysicsConfig, RobotSim};
use crate::render::{CameraView, Gpu, Renderer, Shading};
use crate::robot::RobotSpec;
use crate::scenario::Scenario;
use crate::scenario::runner::{FramePolicy, RunOptions};
use crate::sensor::world_from_robot;
use crate::world::World;

/// The checkout whose shipped scenarios and scripts the benchmarks run: the
/// source tree `sim` was built from, else the current directory.
pub fn checkout() -> PathBuf {
    crate::assets::source_tree().unwrap_or_else(|| PathBuf::from("."))
}

pub fn median(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn write_json<T: Serialize>(out_dir: &Path, name: &str, value: &T) -> Result<()> {
    let json = serde_json::to_vec_pretty(value)?;
    crate::dump::write_atomic(&out_dir.join(name), &json)?;
    Ok(())
}

#[derive(Debug, Serialize)]
pub struct RenderRow {
    pub shading: Shading,
    pub width_px: u32,
    pub height_px: u32,
    pub triangles: usize,
    pub median_ms: f64,
    pub frames_per_sec: f64,
}

#[derive(Debug, Serialize)]
pub struct RenderBench {
    pub adapter: String,
    pub office: Vec<RenderRow>,
    /// 320x240, growing triangle counts.
    pub triangle_scaling: Vec<RenderRow>,
}

fn office_poses() -> Vec<Pose2> {
    (0..20)
        .map(|i| {
            let a = i as f64 / 20.0 * std::f64::consts::TAU;
            Pose2::new(3.0 + 1.6 * a.cos(), 2.5 + 1.2 * a.sin(), a + 1.2)
        })
        .collect()
}

fn time_views(r: &mut Renderer, views: &[CameraView], shading: Shading, reps: usize) -> Result<f64> {
    let mut frame = crate::render::RenderedFrame::default();
    r.render_shaded_into(&views[0], shading, &mut frame)?;
    let mut times = Vec::new();
    for _ in 0..reps {
        for v in views {
            let t = Instant::now();
            r.render_shaded_into(v, shading, &mut frame)?;
            times.push(t.elapsed().as_secs_f64() * 1e3);
        }
    }
    Ok(median(&mut times))
}

/// Frames per second with all outputs read back (colour, depth, instances,
/// semantic map and boxes) in the office, and how cost grows with triangles.
pub fn render(out_dir: &Path, quick: bool) -> Result<RenderBench> {
    let gpu = Gpu::new()?;
    let world = World::from_file(&crate::assets::built_in_path("worlds/office.toml"), 1)?;
    let robot = RobotSpec::builtin("turtlebot2").context("turtlebot2")??;
    let mut r = Renderer::new(gpu.clone(), &world)?;
    let reps = if quick { 3 } else { 15 };
    let mut office = Vec::new();
    let sizes = [(32, 24), (160, 120), (320, 240), (640, 480)];
    for (shading, (w, h)) in [Shading::Textured, Shading::Flat]
        .into_iter()
        .flat_map(|s| sizes.into_iter().map(move |wh| (s, wh)))
    {
        let views: Vec<CameraView> = office_poses()
            .iter()
            .map(|p| CameraView {
                intrinsics: robot.camera.intrinsics(w, h),
                world_from_camera: world_from_robot(p) * robot.camera.robot_from_camera(0.0, robot.camera.tilt_rad),
            })
            .collect();
        let ms = time_views(&mut r, &views, shading, reps)?;
        office.push(RenderRow {
            shading,
            width_px: w,
            height_px: h,
            triangles: r.triangle_count(),
            median_ms: ms,
            frames_per_sec: 1e3 / ms,
        });
    }
    let mut triangle_scaling = Vec::new();
    for grid in [0usize, 6, 12, 24] {
        let mut text = String::from(
            "ambient = 0.35\n[[rooms]]\nname = \"hall\"\npolygon = [[0, 0], [14, 0], [14, 14], [0, 14]]\n[[lights]]\nposition = [7, 7, 2.4]\nintensity = 6.0\n",
        );
        for i in 0..grid {
            for j in 0..grid {
                let x = 1.0 + 12.0 * (i as f64 + 0.5) / grid as f64;
                let y = 1.0 + 12.0 * (j as f64 + 0.5) / grid as f64;
                let class = ["chair", "rack", "dustbin", "plant_pot", "box", "shoe_rack"][(i + j) % 6];
                text.push_str(&format!(
                    "[[obstacles]]\nclass = \"{class}\"\nposition = [{x:.3}, {y:.3}]\nsize_m = [0.3, 0.3, 0.5]\n"
                ));
            }
        }
        let w = World::from_str(&text, Path::new("bench_hall.toml"), 0)?;
        let mut rr = Renderer::new(gpu.clone(), &w)?;
        let views: Vec<CameraView> = (0..12)
            .map(|i| {
                let a = i as f64 / 12.0 * std::f64::consts::TAU;
                let p = Pose2::new(7.0 + 5.5 * a.cos(), 7.0 + 5.5 * a.sin(), a + std::f64::consts::PI);
                CameraView {
                    intrinsics: robot.camera.intrinsics(320, 240),
                    world_from_camera: world_from_robot(&p)
                        * robot.camera.robot_from_camera(0.0, robot.camera.tilt_rad),
                }
            })
            .collect();
        let ms = time_views(&mut rr, &views, Shading::Textured, reps)?;
        triangle_scaling.push(RenderRow {
            shading: Shading::Textured,
            width_px: 320,
            height_px: 240,
            triangles: rr.triangle_count(),
            median_ms: ms,
            frames_per_sec: 1e3 / ms,
        });
    }
    let b = RenderBench {
        adapter: gpu.adapter_summary(),
        office,
        triangle_scaling,
    };
    write_json(out_dir, "render_bench.json", &b)?;
    Ok(b)
}

impl RenderBench {
    pub fn table(&self) -> String {
        let mut s = format!(
            "render benchmark on {} (LP_NUM_THREADS={})\n  office, all outputs read back:\n",
            self.adapter,
            std::env::var("LP_NUM_THREADS").unwrap_or_else(|_| "unset".into())
        );
        for r in &self.office {
            s += &format!(
                "    {:<8} {:>4}x{:<4} {:>6} tris  {:>7.3} ms  {:>7.0} frames/s\n",
                format!("{:?}", r.shading).to_lowercase(),
                r.width_px,
                r.height_px,
                r.triangles,
                r.median_ms,
                r.frames_per_sec
            );
        }
        s += "  triangle scaling at 320x240:\n";
        for r in &self.triangle_scaling {
            s += &format!(
                "    {:>7} tris  {:>7.3} ms  {:>7.0} frames/s\n",
                r.triangles, r.median_ms, r.frames_per_sec
            );
        }
        s
    }
}

#[derive(Debug, Serialize)]
pub struct PhysicsBench {
    pub world: String,
    pub dt_secs: f64,
    pub steps_per_sec: f64,
    pub real_time_factor: f64,
}

/// Physics steps per second for one robot in the office.
pub fn physics(out_dir: &Path, quick: bool) -> Result<PhysicsBench> {
    let world = World::from_file(&crate::assets::built_in_path("worlds/office.toml"), 1)?;
    let robot = RobotSpec::builtin("turtlebot2").context("turtlebot2")??;
    let cfg = PhysicsConfig::default();
    let mut rates = Vec::new();
    for _ in 0..if quick { 2 } else { 7 } {
        let mut sim = RobotSim::new(&world, &robot, Pose2::new(2.6, 2.2, 0.0), cfg, 0);
        let steps = 4000;
        let t = Instant::now();
        for k in 0..steps {
            // Drive in arcs, bumping into things now and then.
            let w = if (k / 400) % 2 == 0 { 0.6 } else { -0.4 };
            let (l, r) = robot.drive.wheel_speeds(0.4, w);
            sim.set_command(WheelCommand {
                v_mps: 0.4,
                w_radps: w,
                left_wheel_radps: l,
                right_wheel_radps: r,
            });
            sim.step();
        }
        rates.push(f64::from(steps) / t.elapsed().as_secs_f64());
    }
    let sps = median(&mut rates);
    let b = PhysicsBench {
        world: world.name.clone(),
        dt_secs: cfg.dt_secs,
        steps_per_sec: sps,
        real_time_factor: sps * cfg.dt_secs,
    };
    write_json(out_dir, "physics_bench.json", &b)?;
    Ok(b)
}

#[derive(Debug, Serialize)]
pub struct ClosedRow {
    pub scenario: String,
    pub width_px: u32,
    pub height_px: u32,
    pub rate_hz: f64,
    pub sim_secs: f64,
    /// Whole run: setup, loop and outputs.
    pub real_time_factor: f64,
    /// The loop alone.
    pub loop_real_time_factor: f64,
    pub setup_ms: f64,
    pub shading: crate::render::Shading,
    pub render_ms: f64,
    pub navigator_ms: f64,
    pub physics_ms_per_sim_sec: f64,
    /// Median ms per call of each perception module (part of `navigator_ms`).
    pub perception_ms: std::collections::BTreeMap<String, f64>,
    /// Wall time per simulated second, split: render, navigator, physics, the rest.
    pub share_render: f64,
    pub share_navigator: f64,
    pub share_physics: f64,
    pub peak_rss_mb: Option<f64>,
}

/// Closed-loop real-time factor of shipped scenarios at several camera
/// resolutions and rates (oracle perception unless the scenario says
/// otherwise); each configuration runs three times (once with `quick`) and
/// the run of median speed is reported.
pub fn closed(out_dir: &Path, quick: bool, learned: bool, scenarios: &[&str]) -> Result<Vec<ClosedRow>> {
    let mut rows = Vec::new();
    let sim_secs: f64 = if quick { 20.0 } else { 60.0 };
    use crate::scenario::CameraShading::{Auto, Textured};
    let configs = if learned {
        vec![(160, 120, 10.0, Auto), (320, 240, 10.0, Auto)]
    } else {
        vec![
            (160, 120, 10.0, Auto),
            (320, 240, 10.0, Auto),
            (640, 480, 10.0, Auto),
            (320, 240, 5.0, Auto),
            (320, 240, 20.0, Auto),
            // What the textures cost when something would read the image.
            (160, 120, 10.0, Textured),
            (320, 240, 10.0, Textured),
        ]
    };
    for name in scenarios {
        let path = checkout().join("scenarios").join(format!("{name}.toml"));
        let mut base = Scenario::from_file(&path)?;
        if learned {
            base = base.with_learned_perception()?;
        }
        for (w, h, hz, shading) in &configs {
            let mut sc = base.clone();
            sc.camera.shading = *shading;
            sc.camera.width_px = *w;
            sc.camera.height_px = *h;
            sc.camera.rate_hz = *hz;
            sc.time_limit_secs = sim_secs.min(base.time_limit_secs);
            let opts = RunOptions {
                out_dir: out_dir.join(format!(
                    "closed_{name}_{w}x{h}_{hz}hz_{:?}{}",
                    shading,
                    if learned { "_learned" } else { "" }
                )),
                frames: FramePolicy::None,
                raw_frames: false,
                progress: false,
                record: Default::default(),
                navigator: None,
            };
            // The host is shared: repeat and keep the run of median speed.
            let mut reps = Vec::new();
            for _ in 0..if quick { 1 } else { 3 } {
                reps.push(crate::scenario::runner::run(&sc, &opts, &AtomicBool::new(false))?);
            }
            reps.sort_by(|a, b| a.timing.real_time_factor.total_cmp(&b.timing.real_time_factor));
            let rep = &reps[reps.len() / 2];
            let t = &rep.timing;
            let per_sim = t.wall_time_secs / rep.sim_time_secs.max(1e-9) * 1e3;
            let frames_per_sim = rep.frames as f64 / rep.sim_time_secs.max(1e-9);
            let r_ms = t.render_ms.mean * frames_per_sim;
            let n_ms = t.navigator_ms.mean * frames_per_sim;
            rows.push(ClosedRow {
                scenario: name.to_string(),
                width_px: *w,
                height_px: *h,
                rate_hz: *hz,
                sim_secs: rep.sim_time_secs,
                real_time_factor: t.real_time_factor,
                loop_real_time_factor: t.loop_real_time_factor,
                setup_ms: t.setup_ms,
                shading: rep.camera_shading,
                render_ms: t.render_ms.median,
                navigator_ms: t.navigator_ms.median,
                perception_ms: t.perception_ms.iter().map(|(k, v)| (k.clone(), v.median)).collect(),
                physics_ms_per_sim_sec: t.physics_ms_per_sim_sec,
                share_render: r_ms / per_sim,
                share_navigator: n_ms / per_sim,
                share_physics: t.physics_ms_per_sim_sec / per_sim,
                peak_rss_mb: t.peak_rss_mb,
            });
        }
    }
    let file = if learned {
        "closed_bench_learned.json"
    } else {
        "closed_bench.json"
    };
    write_json(out_dir, file, &rows)?;
    Ok(rows)
}

/// What recording costs: one configuration, with and without `--record`.
#[derive(Debug, Serialize)]
pub struct RecordRow {
    pub scenario: String,
    pub width_px: u32,
    pub height_px: u32,
    pub sim_secs: f64,
    pub pairs: usize,
    pub rtf_without: f64,
    pub rtf_with: f64,
    /// Median over pairs of (wall time with) / (wall time without) - 1.
    pub slowdown: f64,
    pub mcap_bytes_per_sim_minute: f64,
}

/// `sim bench record`: the office sweep at 160x120 and 320x240, runs with
/// and without the MCAP recording alternating, medians and the paired
/// slowdown.
pub fn record(out_dir: &Path, quick: bool) -> Result<Vec<RecordRow>> {
    let name = "office_sweep";
    let base = Scenario::from_file(&checkout().join("scenarios").join(format!("{name}.toml")))?;
    let sim_secs: f64 = if quick { 20.0 } else { 60.0 };
    let pairs = if quick { 1 } else { 5 };
    let mut rows = Vec::new();
    for (w, h) in [(160u32, 120u32), (320, 240)] {
        let mut sc = base.clone();
        sc.camera.width_px = w;
        sc.camera.height_px = h;
        sc.time_limit_secs = sim_secs;
        let (mut without, mut with, mut ratios, mut bytes) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        for _ in 0..pairs {
            let mut wall = [0.0; 2];
            for (k, recording) in [false, true].into_iter().enumerate() {
                let dir = out_dir.join(format!("record_{w}x{h}_{}", if recording { "on" } else { "off" }));
                let opts = RunOptions {
                    out_dir: dir.clone(),
                    frames: FramePolicy::None,
                    raw_frames: false,
                    progress: false,
                    record: crate::record::RecordOptions {
                        mcap: recording,
                        live: None,
                    },
                    navigator: None,
                };
                let r = crate::scenario::runner::run(&sc, &opts, &AtomicBool::new(false))?;
                wall[k] = r.timing.wall_time_secs;
                if recording {
                    with.push(r.timing.real_time_factor);
                    let b = std::fs::metadata(dir.join("run.mcap")).map(|m| m.len()).unwrap_or(0);
                    bytes.push(b as f64 / (r.sim_time_secs / 60.0).max(1e-9));
                } else {
                    without.push(r.timing.real_time_factor);
                }
            }
            ratios.push(wall[1] / wall[0].max(1e-9) - 1.0);
        }
        let med = |v: &mut Vec<f64>| {
            v.sort_by(f64::total_cmp);
            v[v.len() / 2]
        };
        rows.push(RecordRow {
            scenario: name.into(),
            width_px: w,
            height_px: h,
            sim_secs,
            pairs,
            rtf_without: med(&mut without),
            rtf_with: med(&mut with),
            slowdown: med(&mut ratios),
            mcap_bytes_per_sim_minute: med(&mut bytes),
        });
    }
    write_json(out_dir, "record_bench.json", &rows)?;
    Ok(rows)
}

/// One configuration of `sim bench link`.
#[derive(Debug, Serialize)]
pub struct LinkRow {
    pub scenario: String,
    /// Where the perception modules ran.
    pub perception: String,
    pub width_px: u32,
    pub height_px: u32,
    pub steps: u64,
    pub image_bytes_per_frame: f64,
    pub step_bytes_per_frame: f64,
    pub round_trip_p50_ms: f64,
    pub round_trip_p99_ms: f64,
    /// The same scenario's navigator step in process (median), measured in
    /// the same run: what the round trip adds is transport and coding.
    pub in_process_step_p50_ms: f64,
    /// Reports (without timing) equal the in-process run's.
    pub reports_equal: bool,
}

/// A navigator node started for a benchmark, stopped when dropped.
struct LocalNode(std::process::Child);

impl Drop for LocalNode {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// `sim bench link`: steps through a navigator node in lockstep at 160x120
/// and 320x240 — wall following with RGB-D depth (the navigator alone on
/// the node) and the learned sweep (the networks on the node, only the
/// camera image sent, as the sweeping paper offloads) — against the same
/// runs in process. Without `endpoint` a node is started on loopback.
pub fn link(out_dir: &Path, quick: bool, endpoint: Option<&str>) -> Result<Vec<LinkRow>> {
    let _node = match endpoint {
        Some(_) => None,
        None => {
            let exe = std::env::current_exe()?.with_file_name("cleanbot-node");
            anyhow::ensure!(
                exe.is_file(),
                "{} is missing: build it with `cargo build --release -p cleanbot-node`",
                exe.display()
            );
            let models = crate::learned::default_models_dir();
            let child = std::process::Command::new(&exe)
                .args(["--listen", "tcp/127.0.0.1:17600", "--models"])
                .arg(&models)
                .stderr(std::process::Stdio::null())
                .spawn()
                .with_context(|| format!("starting {}", exe.display()))?;
            Some(LocalNode(child))
        }
    };
    let endpoint = endpoint.unwrap_or("tcp/127.0.0.1:17600");
    let sim_secs = if quick { 8.0 } else { 30.0 };
    let mut rows = Vec::new();
    for (name, learned) in [("wall_door_right", false), ("office_sweep", true)] {
        for (w, h) in [(160u32, 120u32), (320, 240)] {
            let mut sc = Scenario::from_file(&checkout().join("scenarios").join(format!("{name}.toml")))?;
            if learned {
                sc = sc.with_learned_perception()?;
            }
            sc.camera.width_px = w;
            sc.camera.height_px = h;
            sc.time_limit_secs = sim_secs;
            let dir = |what: &str| out_dir.join(format!("link_{name}_{w}x{h}_{what}"));
            let opts = |what: &str, navigator| RunOptions {
                out_dir: dir(what),
                frames: FramePolicy::None,
                raw_frames: false,
                progress: false,
                record: Default::default(),
                navigator,
            };
            let local = crate::scenario::runner::run(&sc, &opts("in_process", None), &AtomicBool::new(false))?;
            let remote = crate::scenario::runner::run(
                &sc,
                &opts("node", Some(crate::link::NodeLinkOptions::new(endpoint))),
                &AtomicBool::new(false),
            )?;
            let decided = |r: &crate::scenario::report::Report| -> Result<serde_json::Value> {
                let mut v = serde_json::to_value(r)?;
                if let Some(o) = v.as_object_mut() {
                    o.remove("timing");
                }
                Ok(v)
            };
            let l = remote.timing.link.clone().unwrap_or_default();
            rows.push(LinkRow {
                scenario: name.into(),
                perception: if learned {
                    "networks on the node".into()
                } else {
                    "oracle on the robot side, RGB-D depth".into()
                },
                width_px: w,
                height_px: h,
                steps: l.steps_sent,
                image_bytes_per_frame: l.image_bytes_mean,
                step_bytes_per_frame: l.step_bytes_mean,
                round_trip_p50_ms: l.round_trip_ms.median,
                round_trip_p99_ms: l.round_trip_p99_ms,
                in_process_step_p50_ms: local.timing.navigator_ms.median,
                reports_equal: decided(&local)? == decided(&remote)?,
            });
        }
    }
    write_json(out_dir, "link_bench.json", &rows)?;
    Ok(rows)
}

pub fn link_table(rows: &[LinkRow], endpoint: &str) -> String {
    let mut s = format!(
        "navigator node at {endpoint}, lockstep (per step: round trip from sending to the reply; the same step in process)\n  scenario          perception                              size      steps  image kB  step kB  RTT p50  RTT p99  in process p50  reports equal\n"
    );
    for r in rows {
        s += &format!(
            "  {:<16}  {:<38}  {:>4}x{:<4} {:>5}  {:>8.1}  {:>7.1}  {:>5.1}ms  {:>5.1}ms  {:>12.1}ms  {}\n",
            r.scenario,
            r.perception,
            r.width_px,
            r.height_px,
            r.steps,
            r.image_bytes_per_frame / 1e3,
            r.step_bytes_per_frame / 1e3,
            r.round_trip_p50_ms,
            r.round_trip_p99_ms,
            r.in_process_step_p50_ms,
            if r.reports_equal { "yes" } else { "NO" }
        );
    }
    s
}

pub fn record_table(rows: &[RecordRow]) -> String {
    let mut s = String::from(
        "recording (medians over pairs of runs, without and with --record, alternating)\n  scenario        size      RTF without  RTF with  slowdown  MCAP MB per simulated minute\n",
    );
    for r in rows {
        s += &format!(
            "  {:<14} {:>4}x{:<4} {:>10.1}x {:>8.1}x {:>8.1}% {:>10.1}\n",
            r.scenario,
            r.width_px,
            r.height_px,
            r.rtf_without,
            r.rtf_with,
            100.0 * r.slowdown,
            r.mcap_bytes_per_sim_minute / 1e6
        );
    }
    s
}

pub fn closed_table(rows: &[ClosedRow]) -> String {
    let mut s = String::from(
        "closed loop (RTF of the whole run and of the loop alone; median per frame; shares of wall time)\n  scenario              size     rate  shading   RTF run  RTF loop  setup    render   navigator  physics/sim-s  [render nav physics other]\n",
    );
    for r in rows {
        s += &format!(
            "  {:<20} {:>4}x{:<4} {:>4.0}Hz  {:<8} {:>6.1}x {:>7.1}x {:>5.0}ms {:>7.2}ms {:>8.2}ms {:>8.2}ms      [{:.0}% {:.0}% {:.0}% {:.0}%]\n",
            r.scenario,
            r.width_px,
            r.height_px,
            r.rate_hz,
            format!("{:?}", r.shading).to_lowercase(),
            r.real_time_factor,
            r.loop_real_time_factor,
            r.setup_ms,
            r.render_ms,
            r.navigator_ms,
            r.physics_ms_per_sim_sec,
            100.0 * r.share_render,
            100.0 * r.share_navigator,
            100.0 * r.share_physics,
            100.0 * (1.0 - r.share_render - r.share_navigator - r.share_physics).max(0.0)
        );
        // Networks: where the navigator's time goes.
        if r.perception_ms.values().any(|ms| *ms > 0.5) {
            let parts: Vec<String> = r.perception_ms.iter().map(|(m, ms)| format!("{m} {ms:.2}")).collect();
            s += &format!("      perception ms per call: {}\n", parts.join(", "));
        }
    }
    s
}

#[derive(Debug, Serialize)]
pub struct NavRow {
    pub task: String,
    pub width_px: u32,
    pub height_px: u32,
    pub median_ms: f64,
    pub p90_ms: f64,
}

#[derive(Debug, Serialize)]
pub struct NavBench {
    pub rows: Vec<NavRow>,
}

impl NavBench {
    pub fn table(&self) -> String {
        let mut s = String::from(
            "navigator step with oracle perception (depth repair, free space, SLIC or line fit, behaviour)\n",
        );
        for r in &self.rows {
            s += &format!(
                "  {:<12} {:>4}x{:<4}  median {:>6.3} ms  p90 {:>6.3} ms\n",
                r.task, r.width_px, r.height_px, r.median_ms, r.p90_ms
            );
        }
        s
    }
}

/// One full navigator step per frame, on frames rendered along a path
/// beforehand (oracle perception answers from their ground truth).
pub fn navigator(out_dir: &Path, quick: bool) -> Result<NavBench> {
    let gpu = Gpu::new()?;
    let mut rows = Vec::new();
    for (scenario, task) in [("office_sweep", "sweep"), ("wall_door_right", "wall_follow")] {
        let sc = Scenario::from_file(&checkout().join("scenarios").join(format!("{scenario}.toml")))?;
        for (w, h) in [(160u32, 120u32), (320, 240)] {
            let mut r = Renderer::new(gpu.clone(), &sc.world)?;
            let k = sc.robot.camera.intrinsics(w, h);
            let rfc = sc.robot.camera.robot_from_camera(sc.camera.pan_rad, sc.camera.tilt_rad);
            // A path: forward from the start with a gentle turn.
            let frames: Vec<(navigator::Frame, crate::render::RenderedFrame)> = (0..60u64)
                .map(|i| {
                    let s = i as f64 * 0.03;
                    let yaw = sc.start.yaw_rad + if task == "sweep" { 0.02 * i as f64 } else { 0.0 };
                    let pose = Pose2::new(sc.start.x_m + s * yaw.cos(), sc.start.y_m + s * yaw.sin(), yaw);
                    let view = CameraView {
                        intrinsics: k,
                        world_from_camera: world_from_robot(&pose) * rfc,
                    };
                    let gt = r.render(&view)?;
                    let frame = navigator::Frame {
                        seq: i,
                        stamp_secs: i as f64 * 0.1,
                        rgb: gt.rgb.clone(),
                        depth: sc.robot.camera.has_depth.then(|| gt.depth.clone()),
                        intrinsics: k,
                        robot_from_camera: rfc,
                    };
                    Ok((frame, gt))
                })
                .collect::<Result<_>>()?;
            let mut times = Vec::new();
            for _ in 0..if quick { 2 } else { 6 } {
                let truth = crate::oracle::shared_truth();
                let perception = crate::scenario::runner::build_perception(&sc, &truth)?;
                let mut nav = navigator::Navigator::new(
                    crate::scenario::runner::robot_model(&sc.robot),
                    sc.task.clone(),
                    sc.navigator,
                    perception,
                )?;
                for (i, (frame, gt)) in frames.iter().enumerate() {
                    {
                        let mut t = crate::oracle::lock(&truth);
                        t.seq = frame.seq;
                        t.frame.clone_from(gt);
                    }
                    let ticks = (i as u16).wrapping_mul(20);
                    let t0 = Instant::now();
                    nav.step(navigator::SensorInput {
                        frame,
                        encoders: navigator::WheelEncoders {
                            left_ticks: ticks,
                            right_ticks: ticks,
                        },
                        now_secs: frame.stamp_secs,
                    })?;
                    times.push(t0.elapsed().as_secs_f64() * 1e3);
                }
            }
            let mut sorted = times.clone();
            sorted.sort_by(f64::total_cmp);
            rows.push(NavRow {
                task: task.into(),
                width_px: w,
                height_px: h,
                median_ms: median(&mut times),
                p90_ms: sorted[sorted.len() * 9 / 10],
            });
        }
    }
    let b = NavBench { rows };
    write_json(out_dir, "navigator_bench.json", &b)?;
    Ok(b)
}

#[derive(Debug, Serialize)]
pub struct ModelRow {
    pub model: String,
    pub backend: String,
    pub threads: usize,
    pub median_ms: f64,
    /// Sum of every output on the fixed input (to compare backends).
    pub output_checksum: f64,
    /// With `--against DIR`: the same-named model of that folder, timed in
    /// runs alternating with this one's (so the host's drifting speed hits
    /// both alike), and the median of the per-pair time ratios `against / this`.
    pub against: Option<AgainstRow>,
    pub error: Option<String>,
}

#[derive(Debug, Serialize)]
pub struct AgainstRow {
    pub dir: PathBuf,
    pub median_ms: f64,
    pub output_checksum: f64,
    pub median_ratio: f64,
}

/// The fixed input of `bench models`: `x[i] = ((37 i) mod 101) / 100`.
fn fixed_input(n: usize) -> Vec<f32> {
    (0..n).map(|i| ((i * 37) % 101) as f32 / 100.0).collect()
}

fn checksum(out: &navigator::learned::Outputs) -> f64 {
    out.tensors.iter().flat_map(|t| t.2.iter()).map(|v| f64::from(*v)).sum()
}

fn load_model(set: &crate::learned::ModelSet, name: &str, threads: usize) -> Result<navigator::learned::OnnxModel> {
    let (spec, bytes, _) = set.bytes(name)?;
    Ok(navigator::learned::OnnxModel::load(&spec, &bytes, threads)?)
}

/// Inference time per frame of every network in a model folder, on the
/// process's backend, with a fixed input (`x[i] = ((37 i) mod 101) / 100`);
/// with `against`, each beside the same-named network of another folder
/// (see [`ModelRow::against`]).
pub fn models(
    out_dir: &Path,
    dir: &Path,
    against: Option<&Path>,
    threads: usize,
    quick: bool,
) -> Result<Vec<ModelRow>> {
    let set = crate::learned::open(dir, threads)?;
    let other = against.map(|d| crate::learned::open(d, threads)).transpose()?;
    let reps = if quick { 10 } else { 60 };
    let mut rows = Vec::new();
    for spec in &set.manifest.models {
        let mut row = ModelRow {
            model: spec.name.clone(),
            backend: crate::learned::backend().to_string(),
            threads,
            median_ms: f64::NAN,
            output_checksum: f64::NAN,
            against: None,
            error: None,
        };
        let loaded = load_model(&set, &spec.name, threads).and_then(|a| {
            let b = other
                .as_ref()
                .map(|o| load_model(o, &spec.name, threads).context(format!("in {}", o.dir.display())))
                .transpose()?;
            Ok((a, b))
        });
        match loaded {
            Err(e) => row.error = Some(format!("{e:#}")),
            Ok((mut a, b)) => {
                let (c, h, w) = a.input_chw();
                let input = fixed_input(c * h * w);
                row.output_checksum = checksum(&a.run(&input)?);
                // The other folder's network, with its own input and checksum.
                let mut b = b
                    .map(|mut m| -> Result<_> {
                        let (c, h, w) = m.input_chw();
                        let x = fixed_input(c * h * w);
                        let sum = checksum(&m.run(&x)?);
                        Ok((m, x, sum))
                    })
                    .transpose()?;
                let (mut ta, mut tb, mut ratios) = (Vec::new(), Vec::new(), Vec::new());
                for _ in 0..reps {
                    let t = Instant::now();
                    a.run(&input)?;
                    let da = t.elapsed().as_secs_f64() * 1e3;
                    ta.push(da);
                    if let Some((m, x, _)) = &mut b {
                        let t = Instant::now();
                        m.run(x)?;
                        let db = t.elapsed().as_secs_f64() * 1e3;
                        tb.push(db);
                        ratios.push(db / da);
                    }
                }
                row.median_ms = median(&mut ta);
                if let (Some(o), Some((_, _, sum))) = (&other, b) {
                    row.against = Some(AgainstRow {
                        dir: o.dir.clone(),
                        median_ms: median(&mut tb),
                        output_checksum: sum,
                        median_ratio: median(&mut ratios),
                    });
                }
            }
        }
        rows.push(row);
    }
    write_json(
        out_dir,
        &format!(
            "models_bench_{}_{threads}t.json",
            if crate::learned::backend() == "tract" {
                "tract"
            } else {
                "ort"
            }
        ),
        &rows,
    )?;
    Ok(rows)
}

#[derive(Debug, Serialize)]
pub struct OpShare {
    /// tract's name for the operator (after optimisation: `OptMatMul`,
    /// `DepthWiseConv`, `DeconvSum`, ...), or the node's name in `nodes`.
    pub name: String,
    pub ms_per_run: f64,
    pub calls_per_run: usize,
    pub share: f64,
}

#[derive(Debug, Serialize)]
pub struct ModelProfile {
    pub model: String,
    /// Median of whole runs while profiling (each node timed separately, so
    /// a little above an unprofiled run).
    pub median_ms: f64,
    pub ops: Vec<OpShare>,
    /// The ten costliest nodes.
    pub nodes: Vec<OpShare>,
}

/// Where tract spends a network's time: every node of the optimised plan
/// timed over the runs, summed by operator and by node.
pub fn models_per_op(out_dir: &Path, dir: &Path, quick: bool) -> Result<Vec<ModelProfile>> {
    use std::collections::BTreeMap;
    use tract_onnx::prelude::*;
    use tract_onnx::tract_core::plan::{SimpleState, eval};

    let set = crate::learned::open(dir, 1)?;
    let runs = if quick { 10 } else { 60 };
    let mut out = Vec::new();
    for spec in &set.manifest.models {
        let (spec, bytes, path) = set.bytes(&spec.name)?;
        let plan = tract_onnx::onnx()
            .model_for_read(&mut bytes.as_slice())
            .and_then(|m| m.into_optimized())
            .and_then(|m| m.into_runnable())
            .map_err(|e| anyhow::anyhow!("{}: tract cannot load it: {e}", path.display()))?;
        let shape = spec.input.shape.to_vec();
        let input: Tensor = tract_ndarray::ArrayD::from_shape_vec(shape.clone(), fixed_input(shape.iter().product()))
            .context("input shape")?
            .into_tensor();
        let mut state = SimpleState::new(&plan).map_err(|e| anyhow::anyhow!("{e}"))?;
        for _ in 0..3 {
            state
                .run(tvec!(input.clone().into()))
                .map_err(|e| anyhow::anyhow!("{}: {e}", spec.name))?;
        }
        let mut by_op: BTreeMap<String, (f64, usize)> = BTreeMap::new();
        let mut by_node: BTreeMap<usize, (String, f64)> = BTreeMap::new();
        let mut whole = Vec::new();
        for _ in 0..runs {
            let t0 = Instant::now();
            state
                .run_plan_with_eval(tvec!(input.clone().into()), |ctx, st, node, inputs| {
                    let t = Instant::now();
                    let r = eval(ctx, st, node, inputs);
                    let ms = t.elapsed().as_secs_f64() * 1e3;
                    let e = by_op.entry(node.op().name().to_string()).or_default();
                    e.0 += ms;
                    e.1 += 1;
                    by_node
                        .entry(node.id)
                        .or_insert_with(|| (format!("{} ({})", node.name, node.op().name()), 0.0))
                        .1 += ms;
                    r
                })
                .map_err(|e| anyhow::anyhow!("{}: {e}", spec.name))?;
            whole.push(t0.elapsed().as_secs_f64() * 1e3);
        }
        let total: f64 = by_op.values().map(|v| v.0).sum::<f64>().max(1e-12);
        let n = runs as f64;
        let mut ops: Vec<OpShare> = by_op
            .into_iter()
            .map(|(name, (ms, calls))| OpShare {
                name,
                ms_per_run: ms / n,
                calls_per_run: calls / runs,
                share: ms / total,
            })
            .collect();
        ops.sort_by(|a, b| b.ms_per_run.total_cmp(&a.ms_per_run));
        let mut nodes: Vec<OpShare> = by_node
            .into_values()
            .map(|(name, ms)| OpShare {
                name,
                ms_per_run: ms / n,
                calls_per_run: 1,
                share: ms / total,
            })
            .collect();
        nodes.sort_by(|a, b| b.ms_per_run.total_cmp(&a.ms_per_run));
        nodes.truncate(10);
        out.push(ModelProfile {
            model: spec.name.clone(),
            median_ms: median(&mut whole),
            ops,
            nodes,
        });
    }
    write_json(out_dir, "models_profile_tract.json", &out)?;
    Ok(out)
}

pub fn models_profile_table(rows: &[ModelProfile]) -> String {
    let mut s = String::from("where tract spends each network's time (fixed 160x120 input; every node timed)\n");
    for r in rows {
        s += &format!("  {:<24} {:>7.3} ms per run\n", r.model, r.median_ms);
        for o in r.ops.iter().filter(|o| o.share >= 0.01) {
            s += &format!(
                "      {:<28} {:>7.3} ms {:>5.1} %  ({} calls)\n",
                o.name,
                o.ms_per_run,
                100.0 * o.share,
                o.calls_per_run
            );
        }
        if let Some(n) = r.nodes.first() {
            s += &format!("      costliest node: {} {:.3} ms\n", n.name, n.ms_per_run);
        }
    }
    s
}

pub fn models_table(rows: &[ModelRow]) -> String {
    let mut s = String::from("network inference per frame (fixed 160x120 input)\n");
    for r in rows {
        match &r.error {
            Some(e) => s += &format!("  {:<20} error: {e}\n", r.model),
            None => {
                s += &format!(
                    "  {:<24} {:>7.3} ms  checksum {:>14.4}  [{} , {} thread(s)]\n",
                    r.model, r.median_ms, r.output_checksum, r.backend, r.threads
                );
                if let Some(a) = &r.against {
                    s += &format!(
                        "  {:<24} {:>7.3} ms  checksum {:>14.4}  {} (paired: {:.3}x the time)\n",
                        "",
                        a.median_ms,
                        a.output_checksum,
                        a.dir.display(),
                        a.median_ratio
                    );
                }
            }
        }
    }
    s
}
