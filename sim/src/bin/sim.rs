//! `sim`: run scenarios, render views, generate datasets, evaluate perception.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result, bail};
use clap::{Args, Parser, Subcommand};
use navigator::Pose2;
use sim::render::{CameraView, Gpu, Renderer};
use sim::robot::RobotSpec;
use sim::world::World;

#[derive(Parser, Debug)]
#[command(name = "sim", version, about = "Simulation-backed development environment for vision-only cleaning robots")]
#[command(args_conflicts_with_subcommands = true)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Render one camera view of a world, without a scenario.
    Render(RenderArgs),
}

#[derive(Args, Debug)]
struct RenderArgs {
    /// World file.
    world: PathBuf,
    /// Robot whose camera to use (`turtlebot2`, `hsr`, or a robot file).
    #[arg(long, default_value = "turtlebot2")]
    robot: String,
    /// Robot pose `x,y,yaw_rad` in the world.
    #[arg(long, allow_hyphen_values = true, conflicts_with = "spawn")]
    pose: Option<String>,
    /// Named spawn pose of the world (default: the first).
    #[arg(long)]
    spawn: Option<String>,
    /// Resolution `WIDTHxHEIGHT` (default: the camera's native one).
    #[arg(long)]
    size: Option<String>,
    /// Head pan / camera tilt override in radians.
    #[arg(long, allow_hyphen_values = true)]
    pan: Option<f32>,
    #[arg(long, allow_hyphen_values = true)]
    tilt: Option<f32>,
    /// Seed for litter scatters.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Output folder.
    #[arg(long, default_value = "render_out")]
    out: PathBuf,
}

fn parse_size(s: &str) -> Result<(u32, u32)> {
    let (w, h) = s.split_once('x').context("--size must look like 320x240")?;
    let (w, h): (u32, u32) = (w.trim().parse()?, h.trim().parse()?);
    if w == 0 || h == 0 {
        bail!("--size must be positive");
    }
    Ok((w, h))
}

fn parse_pose(s: &str) -> Result<Pose2> {
    let v: Vec<f64> = s
        .split(',')
        .map(|x| x.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .context("--pose must be x,y,yaw_rad")?;
    if v.len() != 3 || v.iter().any(|x| !x.is_finite()) {
        bail!("--pose must be three finite numbers x,y,yaw_rad");
    }
    Ok(Pose2::new(v[0], v[1], v[2]))
}

fn render(args: &RenderArgs) -> Result<()> {
    let world = World::from_file(&args.world, args.seed)?;
    let robot = RobotSpec::resolve(&args.robot, &std::env::current_dir()?)?;
    let pose = match (&args.pose, &args.spawn) {
        (Some(p), _) => parse_pose(p)?,
        (None, name) => {
            let s = match name {
                Some(n) => world.spawn(n).with_context(|| format!("{}: no spawn named `{n}`", args.world.display()))?,
                None => world.spawns.first().with_context(|| format!("{}: no spawns; pass --pose", args.world.display()))?,
            };
            Pose2::new(f64::from(s.x_m), f64::from(s.y_m), f64::from(s.yaw_rad))
        }
    };
    let (w, h) = match &args.size {
        Some(s) => parse_size(s)?,
        None => (robot.camera.width_px, robot.camera.height_px),
    };
    let gpu = Gpu::new()?;
    let mut renderer = Renderer::new(gpu, &world)?;
    let view = CameraView {
        intrinsics: robot.camera.intrinsics(w, h),
        world_from_camera: sim::sensor::world_from_robot(&pose)
            * robot.camera.robot_from_camera(args.pan.unwrap_or(robot.camera.pan_rad), args.tilt.unwrap_or(robot.camera.tilt_rad)),
    };
    let frame = renderer.render(&view)?;
    let max_depth = robot.camera.depth_range_m.map(|r| r.1).unwrap_or(8.0);
    sim::dump::save_frame(&args.out, "view", &frame, max_depth)?;
    println!(
        "rendered {}x{} of {} ({} triangles, {} instances visible) into {}",
        w,
        h,
        world.name,
        renderer.triangle_count(),
        frame.boxes.len(),
        args.out.display()
    );
    Ok(())
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match &cli.command {
        Some(Command::Render(a)) => render(a),
        None => {
            eprintln!("scenario running arrives with the scenario runner");
            Ok(())
        }
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(2)
        }
    }
}
