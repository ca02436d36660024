//! `sim`: run scenarios, render views, generate datasets, evaluate perception.

/// The per-frame buffers of network inference fragment glibc's heap: a
/// ten-minute learned sweep at 320x240 grew to 0.9 GB resident with it, and
/// stays flat with mimalloc.
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

use std::io::IsTerminal;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use anyhow::{Context, Result, bail};
use clap::{Args, Parser, Subcommand};
use navigator::Pose2;
use sim::render::{CameraView, Gpu, Renderer};
use sim::robot::RobotSpec;
use sim::scenario::Scenario;
use sim::scenario::runner::{FramePolicy, RunOptions};
use sim::world::World;

#[derive(Parser, Debug)]
#[command(
    name = "sim",
    version,
    about = "Simulation-backed development environment for vision-only cleaning robots"
)]
#[command(args_conflicts_with_subcommands = true)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
    #[command(flatten)]
    run: RunArgs,
    /// Asset folder (models/, datasets/); default: CLEANBOT_ASSETS, else
    /// `assets/` next to the executable, else the source tree sim was built
    /// from. Robot specs, the font, the shipped worlds and the default
    /// scenario are compiled in.
    #[arg(long, global = true, value_name = "DIR")]
    assets: Option<PathBuf>,
}

/// Inference backend choice shared by the commands that run networks.
#[derive(Args, Debug, Clone, Default)]
struct BackendArgs {
    /// Run networks on ONNX Runtime from this shared library (e.g. the PyPI
    /// wheel's onnxruntime/capi/libonnxruntime.so.1.31.1) instead of tract.
    /// Also `CLEANBOT_ONNXRUNTIME`.
    #[arg(long)]
    onnxruntime: Option<PathBuf>,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Run a scenario (the same as giving the scenario file directly).
    Run(RunArgs),
    /// Render one camera view of a world, without a scenario.
    Render(RenderArgs),
    /// Benchmarks: rendering, physics, SLIC against scikit-image, the closed loop.
    Bench(BenchArgs),
    /// Generate a synthetic dataset from a spec (domain-randomised scenes).
    Dataset(DatasetArgs),
    /// Score a perception implementation on a dataset split.
    Eval(EvalArgs),
    /// Run a study (scenarios x overrides x seeds) on local workers, or one
    /// shard of it; `sim study merge DIR` summarises a study folder.
    Study(StudyArgs),
}

#[derive(Args, Debug)]
#[command(args_conflicts_with_subcommands = true)]
struct StudyArgs {
    #[command(subcommand)]
    action: Option<StudyAction>,
    #[command(flatten)]
    run: StudyRunArgs,
}

#[derive(Subcommand, Debug)]
enum StudyAction {
    /// Merge every cell's report in a study folder (all shards) into
    /// summary.json, summary.md, timing.json, timing.md and plots/.
    Merge {
        /// The study folder (`--out` of `sim study`).
        dir: PathBuf,
    },
}

#[derive(Args, Debug)]
struct StudyRunArgs {
    #[command(flatten)]
    backend: BackendArgs,
    /// Study file (TOML: scenarios, seeds, set, matrix, parts, axes).
    study: Option<PathBuf>,
    /// Study folder, shared by all shards (default: runs/studies/<name>).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Runs at once (default: the machine's cores).
    #[arg(long)]
    workers: Option<usize>,
    /// Run only shard K of N (K from 1). Without it the shard comes from
    /// JOB_COMPLETION_INDEX (Kubernetes, with --shards) or
    /// SLURM_ARRAY_TASK_ID / SLURM_ARRAY_TASK_COUNT (Slurm), else the whole
    /// study runs.
    #[arg(long, value_name = "K/N")]
    shard: Option<String>,
    /// How many shards a scheduler runs (a Kubernetes Job's completions).
    #[arg(long, value_name = "N")]
    shards: Option<usize>,
    /// Print the shard's cells and exit.
    #[arg(long)]
    list: bool,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
}

#[derive(Args, Debug)]
struct DatasetArgs {
    /// Dataset spec (e.g. assets/datasets/small.toml).
    spec: PathBuf,
    /// Output folder.
    #[arg(long)]
    out: PathBuf,
    /// Complete an interrupted dataset: regenerate only the missing frames.
    #[arg(long)]
    resume: bool,
    #[arg(long)]
    quiet: bool,
}

#[derive(Args, Debug)]
struct EvalArgs {
    #[command(flatten)]
    backend: BackendArgs,
    /// Dataset folder (with dataset.json).
    dataset: PathBuf,
    /// `oracle`, `learned`, `learned:models=DIR,seg=MODEL,depth=MODEL` (any of
    /// the three), or `perturbed:dx=PIXELS,depth=SCALE`.
    #[arg(long, default_value = "oracle")]
    perception: String,
    #[arg(long, default_value = "test")]
    split: String,
    /// Evaluate at most this many frames.
    #[arg(long)]
    limit: Option<usize>,
    /// Where to write the JSON (default: <dataset>/eval_<split>_<perception>.json).
    #[arg(long)]
    out: Option<PathBuf>,
    #[arg(long)]
    quiet: bool,
}

#[derive(Args, Debug)]
struct RunArgs {
    #[command(flatten)]
    backend: BackendArgs,
    /// Scenario file (default: the shipped default scenario).
    scenario: Option<PathBuf>,
    /// Output folder (default: runs/<scenario name>).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Annotated frame dumps: `none`, `events`, `every:N` or `window:T0-T1` (seconds).
    #[arg(long, default_value = "events")]
    frames: String,
    /// With each dumped frame, also write the camera image as the navigator
    /// got it (`frame_N_camera.png`) and the ground-truth boxes
    /// (`frame_N_truth.json`), for rerunning networks offline.
    #[arg(long)]
    raw_frames: bool,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
    /// Override the scenario's seed.
    #[arg(long, conflicts_with = "seeds")]
    seed: Option<u64>,
    /// Run once per seed, each into OUT/seed_N, and write the batch's table
    /// to OUT/seeds.md and OUT/seeds.json as it goes: `1-5`, `1,4,9` or
    /// both (`1-3,7`). Exits 0 only when every run passes.
    #[arg(long)]
    seeds: Option<String>,
    /// Set a scenario key for this run, as the file would: `--set
    /// task.retrace_tight_spots=true`, `--set
    /// navigator.free_space.clearance_margin_m=0.08` (repeatable; the value
    /// is TOML, else a string).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    set: Vec<String>,
    /// Override the scenario's time limit (seconds).
    #[arg(long)]
    time_limit: Option<f64>,
    /// Write the run as an MCAP recording, `OUT/run.mcap`, for Foxglove
    /// (also the scenario's `record = true`); `OUT/recording.json` says
    /// whether it is complete.
    #[arg(long)]
    record: bool,
    /// Serve the run live over Foxglove's WebSocket protocol, on ADDR
    /// (default 127.0.0.1:8765), paced at wall-clock time times --speed.
    #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = sim::record::LiveOptions::DEFAULT_ADDR)]
    live: Option<String>,
    /// Simulated seconds per wall-clock second for --live.
    #[arg(long, default_value_t = 1.0, requires = "live")]
    speed: f64,
    /// Drive through a navigator node (`cleanbot-node`) at this Zenoh
    /// endpoint instead of the navigator in this process, e.g.
    /// `tcp/127.0.0.1:7447` (needs a sim built with `--features sim/offload`).
    #[arg(long, value_name = "ENDPOINT")]
    navigator: Option<String>,
    /// With --navigator: `lockstep` (each step waits for its reply; the run
    /// equals the in-process run) or `realtime` (wall-clock pace, the
    /// measured round trip is the latency).
    #[arg(long, default_value = "lockstep", requires = "navigator")]
    link_mode: String,
    /// With --navigator: the namespace of the robot's topics.
    #[arg(long, default_value = "cleanbot", requires = "navigator")]
    namespace: String,
    /// With --navigator: a file whose first line is the key the node
    /// requires (also CLEANBOT_NODE_KEY).
    #[arg(long, value_name = "FILE", requires = "navigator")]
    key_file: Option<PathBuf>,
    /// Replace every oracle perception module by the shipped networks (oracle
    /// depth becomes the depth sensor or the RGB-Delta network), judged by
    /// the scenario's `[learned_criteria]` when it has them.
    #[arg(long)]
    learned: bool,
}

#[derive(Args, Debug)]
struct BenchArgs {
    #[command(flatten)]
    backend: BackendArgs,
    /// What to measure.
    #[arg(value_enum)]
    what: BenchWhat,
    /// Output folder for the benchmark's files.
    #[arg(long, default_value = "bench_out")]
    out: PathBuf,
    /// Fewer repetitions (for a quick look).
    #[arg(long)]
    quick: bool,
    /// Model folder for `bench models` (default: the asset folder's models/).
    #[arg(long)]
    models: Option<PathBuf>,
    /// `bench models`: also time the same-named networks of this model
    /// folder, in runs alternating with the first folder's, and report the
    /// median ratio (a rewritten or retrained network against the shipped one).
    #[arg(long)]
    against: Option<PathBuf>,
    /// `bench models`: where tract spends each network's time, by operator
    /// and by node (tract only).
    #[arg(long, conflicts_with = "against")]
    per_op: bool,
    /// `bench link`: a running navigator node's endpoint (default: start one on loopback).
    #[arg(long, value_name = "ENDPOINT")]
    endpoint: Option<String>,
    /// Intra-op threads for `bench models` (ONNX Runtime; tract runs on one).
    #[arg(long, default_value_t = 1)]
    threads: usize,
    /// `bench closed` on the shipped networks (as `sim run --learned`), at
    /// 160x120 and 320x240, 10 Hz.
    #[arg(long)]
    learned: bool,
}

#[derive(clap::ValueEnum, Clone, Copy, Debug)]
enum BenchWhat {
    Render,
    Physics,
    Slic,
    Navigator,
    Closed,
    Models,
    /// What `--record` costs in real-time factor, and its bytes.
    Record,
    /// Round trips through a navigator node (`--endpoint`, else one started
    /// on loopback), against the same runs in process.
    Link,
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
    if !(8..=4096).contains(&w) || !(8..=4096).contains(&h) {
        bail!("--size: width and height must lie in 8..=4096 pixels, got {w}x{h}");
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
    for (flag, v) in [("--pan", args.pan), ("--tilt", args.tilt)] {
        if let Some(v) = v
            && !(v.is_finite() && v.abs() <= std::f32::consts::PI)
        {
            bail!("{flag} must be an angle in radians within [-pi, pi], got {v}");
        }
    }
    let world = World::from_file(&args.world, args.seed)?;
    let robot = RobotSpec::resolve(&args.robot, &std::env::current_dir()?)?;
    let pose = match (&args.pose, &args.spawn) {
        (Some(p), _) => parse_pose(p)?,
        (None, name) => {
            let s = match name {
                Some(n) => world
                    .spawn(n)
                    .with_context(|| format!("{}: no spawn named `{n}`", args.world.display()))?,
                None => world
                    .spawns
                    .first()
                    .with_context(|| format!("{}: no spawns; pass --pose", args.world.display()))?,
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
            * robot.camera.robot_from_camera(
                args.pan.unwrap_or(robot.camera.pan_rad),
                args.tilt.unwrap_or(robot.camera.tilt_rad),
            ),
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

/// Outcome of a scenario run, as an exit code: 0 passed, 1 ran and failed
/// (or was interrupted), 2 bad input or environment.
fn run(args: &RunArgs) -> Result<u8> {
    let mut file = match &args.scenario {
        Some(p) => Scenario::from_file(p)?,
        None => Scenario::default_scenario()?,
    };
    if !args.set.is_empty() {
        file = file.with_overrides(&args.set)?;
    }
    if let Some(t) = args.time_limit
        && !(t.is_finite() && t > 0.0 && t <= 86_400.0)
    {
        bail!("--time-limit must be a number of seconds in (0, 86400] (a day), got {t}");
    }
    if let Some(s) = args.seed {
        check_seed("--seed", s)?;
    }
    let seeds = args.seeds.as_deref().map(parse_seeds).transpose()?;
    // The file as run with one seed: reseeding reloads the file, so the
    // time limit and the learned choice come after it.
    let prepare = |seed: Option<u64>| -> Result<Scenario> {
        let mut sc = match seed {
            Some(seed) => Scenario::reseeded(&file, seed)?,
            None => file.clone(),
        };
        if let Some(t) = args.time_limit {
            sc.time_limit_secs = t;
        }
        if args.learned {
            sc = sc.with_learned_perception()?;
        }
        Ok(sc)
    };
    let scenario = prepare(args.seed)?;
    let frames: FramePolicy = args
        .frames
        .parse()
        .map_err(|e: String| anyhow::anyhow!("--frames {e}"))?;
    let out_dir = args
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("runs").join(&scenario.name));
    let stop = Arc::new(AtomicBool::new(false));
    {
        let stop = Arc::clone(&stop);
        // A second Ctrl-C while the run winds down kills the process as usual.
        let _ = ctrlc::set_handler(move || {
            if stop.swap(true, Ordering::SeqCst) {
                std::process::exit(130);
            }
        });
    }
    let live = args
        .live
        .as_deref()
        .map(|a| sim::record::LiveOptions::parse(a, args.speed))
        .transpose()
        .map_err(|e| anyhow::anyhow!("--live {e}"))?;
    if live.is_some() && seeds.is_some() {
        bail!("--live serves one run: give --seed, not --seeds");
    }
    if let Some(l) = &live {
        eprintln!(
            "live view: ws://{}:{} (Foxglove: Open connection -> Foxglove WebSocket), at {}x real time",
            l.host, l.port, l.speed
        );
    }
    let navigator = match &args.navigator {
        None => None,
        Some(endpoint) => {
            let mut link = sim::link::NodeLinkOptions::new(endpoint);
            link.mode = args
                .link_mode
                .parse()
                .map_err(|e: String| anyhow::anyhow!("--link-mode {e}"))?;
            link.namespace = args.namespace.clone();
            link.key = cleanbot_node::protocol::read_key(args.key_file.as_deref())
                .map_err(|e| anyhow::anyhow!("--key-file: {e}"))?;
            Some(link)
        }
    };
    let opts = RunOptions {
        out_dir: out_dir.clone(),
        frames,
        raw_frames: args.raw_frames,
        progress: !args.quiet && std::io::stderr().is_terminal(),
        record: sim::record::RecordOptions {
            mcap: args.record || scenario.record,
            live,
        },
        navigator,
    };
    eprintln!(
        "running {} ({} on {}, {} s limit, {}) -> {}",
        scenario.name,
        scenario.task_kind(),
        scenario.world.name,
        scenario.time_limit_secs,
        match (&args.seeds, &seeds) {
            (Some(spec), Some(list)) => format!("seeds {spec}: {} runs", list.len()),
            _ => format!("seed {}", scenario.seed),
        },
        out_dir.display()
    );
    if let Some(seeds) = seeds {
        return run_seeds(&scenario.name, &seeds, &prepare, &opts, &stop);
    }
    let report = sim::scenario::runner::run(&scenario, &opts, &stop)?;
    for c in &report.criteria {
        eprintln!(
            "  {} {}: {:.4} {} {:.4}",
            if c.passed { "ok  " } else { "FAIL" },
            c.name,
            c.measured,
            c.comparison,
            c.bound
        );
    }
    if let Some(l) = &report.litter {
        let m = l.missed;
        eprintln!(
            "  litter: {} of {} collected; {} in view, {} detected; of the reachable missed, {} never in view, {} never detected, {} detected but not collected (map.png)",
            l.collected, l.total, l.in_view, l.detected, m.never_in_view, m.never_detected, m.not_collected
        );
    }
    if let Some(b) = &report.blocks {
        eprintln!(
            "  ways blocked: {} times, {} by a litter item, {} by a phantom point (more than 0.2 m from anything standing); {} targets given up as unreachable, {} after a litter block, {} after a phantom block",
            b.path_blocked,
            b.by_litter,
            b.by_phantom,
            b.targets_unreachable,
            b.unreachable_after_litter,
            b.unreachable_after_phantom
        );
        if !b.phantom_sources.is_empty() {
            let by: Vec<String> = b
                .phantom_sources
                .iter()
                .map(|(source, n)| {
                    format!(
                        "{n} {}",
                        serde_json::to_value(source).unwrap_or_default().as_str().unwrap_or("?")
                    )
                })
                .collect();
            eprintln!("  phantom points that blocked a way came from: {}", by.join(", "));
        }
    }
    if let Some(m) = &report.map {
        eprintln!(
            "  map: {} cells seen, {} occupied, {} of them ({:.1} %) more than {:.2} m from anything standing (nav_map.png)",
            m.known_cells,
            m.occupied_cells,
            m.phantom_cells,
            100.0 * m.phantom_share,
            m.phantom_distance_m
        );
    }
    eprintln!(
        "{}: {:.1} s simulated in {:.1} s (real-time factor {:.1}x); report: {}",
        report.status.to_uppercase(),
        report.sim_time_secs,
        report.timing.wall_time_secs,
        report.timing.real_time_factor,
        out_dir.join("report.json").display()
    );
    Ok(if report.passed { 0 } else { 1 })
}

/// Seeds are TOML integers in scenario files: at most `i64::MAX`.
fn check_seed(flag: &str, seed: u64) -> Result<()> {
    sim::scenario::check_seed(seed).map_err(|e| anyhow::anyhow!("{flag}: {e}"))
}

/// `--seeds`: `1-5`, `1,4,9`, `1-3,7`.
fn parse_seeds(spec: &str) -> Result<Vec<u64>> {
    sim::scenario::parse_seeds(spec).map_err(|e| anyhow::anyhow!("--seeds {spec}: {e}"))
}

/// One run per seed into `OUT/seed_N`; the table is rewritten after each.
fn run_seeds(
    name: &str,
    seeds: &[u64],
    prepare: &dyn Fn(Option<u64>) -> Result<Scenario>,
    opts: &RunOptions,
    stop: &Arc<AtomicBool>,
) -> Result<u8> {
    use sim::scenario::report::{SeedRow, seeds_markdown};
    std::fs::create_dir_all(&opts.out_dir).with_context(|| format!("creating {}", opts.out_dir.display()))?;
    let mut rows = Vec::new();
    for (i, seed) in seeds.iter().enumerate() {
        if stop.load(Ordering::SeqCst) {
            break;
        }
        let sc = prepare(Some(*seed))?;
        let out_dir = opts.out_dir.join(format!("seed_{seed}"));
        let run_opts = RunOptions {
            out_dir: out_dir.clone(),
            ..opts.clone()
        };
        let report = sim::scenario::runner::run(&sc, &run_opts, stop)?;
        let row = SeedRow::from_report(&report);
        eprintln!(
            "[{}/{}] seed {seed}: {}{}{}, {} contacts ({:.1} s simulated at {:.1}x) -> {}",
            i + 1,
            seeds.len(),
            report.status,
            if row.failed.is_empty() {
                String::new()
            } else {
                format!(" ({})", row.failed.join(", "))
            },
            match (row.litter_collected, row.litter_total) {
                (Some(c), Some(t)) => format!(", litter {c} of {t}"),
                _ => String::new(),
            },
            row.contacts,
            report.sim_time_secs,
            report.timing.real_time_factor,
            out_dir.display()
        );
        rows.push(row);
        let table = seeds_markdown(name, &rows);
        sim::dump::write_atomic(&opts.out_dir.join("seeds.md"), table.as_bytes())?;
        let json = serde_json::to_vec_pretty(&rows)?;
        sim::dump::write_atomic(&opts.out_dir.join("seeds.json"), &json)?;
    }
    eprint!("{}", seeds_markdown(name, &rows));
    eprintln!("tables: {}", opts.out_dir.join("seeds.md").display());
    let all = rows.len() == seeds.len() && rows.iter().all(|r| r.passed);
    Ok(if all { 0 } else { 1 })
}

/// `sim study`: 0 when every cell of the shard has a complete report, 1
/// when some could not run or the study was stopped.
fn study(args: &StudyArgs, assets: Option<&PathBuf>) -> Result<u8> {
    use sim::study::{Shard, Study, exec, merge};
    if let Some(StudyAction::Merge { dir }) = &args.action {
        let m = merge::merge(dir)?;
        eprint!("{}", merge::summary_markdown(&m.summary));
        eprintln!(
            "wrote {}, summary.md, timing.json, timing.md and {} plots",
            dir.join("summary.json").display(),
            m.plots.len()
        );
        return Ok(if m.summary.missing.is_empty() { 0 } else { 1 });
    }
    let a = &args.run;
    let Some(file) = &a.study else {
        bail!("give a study file (`sim study STUDY.toml`) or `sim study merge DIR`");
    };
    let study = Study::from_file(file)?;
    let shard = match &a.shard {
        Some(s) => Shard::parse(s)?,
        None => Shard::from_scheduler(&|k| std::env::var(k).ok(), a.shards)?.unwrap_or(Shard::WHOLE),
    };
    if a.list {
        for c in study.shard(shard) {
            println!("{}\t{}", c.index, c.id);
        }
        return Ok(0);
    }
    let out_dir = a
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("runs").join("studies").join(&study.name));
    let workers = a
        .workers
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    if workers == 0 || workers > 256 {
        bail!("--workers must lie in 1..=256, got {workers}");
    }
    let stop = Arc::new(AtomicBool::new(false));
    {
        let stop = Arc::clone(&stop);
        let _ = ctrlc::set_handler(move || {
            if stop.swap(true, Ordering::SeqCst) {
                std::process::exit(130);
            }
        });
    }
    let opts = exec::ExecOptions {
        exe: std::env::current_exe().context("finding this executable to run the cells with")?,
        out_dir: out_dir.clone(),
        workers,
        shard,
        progress: !a.quiet && std::io::stderr().is_terminal(),
        assets: assets.cloned(),
        onnxruntime: a.backend.onnxruntime.clone(),
    };
    eprintln!(
        "study {}: {} cells, shard {shard} holds {}, {workers} workers -> {}",
        study.name,
        study.cells.len(),
        study.shard(shard).count(),
        out_dir.display()
    );
    let r = exec::execute(&study, &opts, &stop)?;
    for e in &r.errors {
        eprintln!("error: {e}");
    }
    eprintln!(
        "shard {}: {} ran ({} passed, {} failed), {} already done, {} errors, {} not run; {:.0} s, {:.0} runs per hour",
        r.shard,
        r.passed + r.failed,
        r.passed,
        r.failed,
        r.skipped,
        r.errors.len(),
        r.interrupted,
        r.wall_time_secs,
        r.runs_per_hour
    );
    if exec::all_complete(&study, &out_dir) {
        let m = merge::merge(&out_dir)?;
        eprintln!(
            "every cell is complete: {} ({} plots)",
            out_dir.join("summary.md").display(),
            m.plots.len()
        );
    } else if shard.count > 1 {
        eprintln!("when every shard is done: sim study merge {}", out_dir.display());
    }
    Ok(if r.errors.is_empty() && r.interrupted == 0 {
        0
    } else {
        1
    })
}

fn bench(args: &BenchArgs) -> Result<()> {
    std::fs::create_dir_all(&args.out).with_context(|| format!("creating {}", args.out.display()))?;
    match args.what {
        BenchWhat::Render => println!("{}", sim::bench::render(&args.out, args.quick)?.table()),
        BenchWhat::Physics => {
            let b = sim::bench::physics(&args.out, args.quick)?;
            println!(
                "physics: {:.0} steps/s for one robot in {} (dt {} s: {:.0}x real time)",
                b.steps_per_sec, b.world, b.dt_secs, b.real_time_factor
            );
        }
        BenchWhat::Slic => {
            let mut opts = sim::bench::slic::SlicBenchOptions {
                out_dir: args.out.join("slic"),
                ..Default::default()
            };
            if args.quick {
                opts.views = 4;
                opts.repetitions = 5;
            }
            println!("{}", sim::bench::slic::run(&opts)?.table());
        }
        BenchWhat::Navigator => println!("{}", sim::bench::navigator(&args.out, args.quick)?.table()),
        BenchWhat::Record => println!(
            "{}",
            sim::bench::record_table(&sim::bench::record(&args.out, args.quick)?)
        ),
        BenchWhat::Link => {
            let rows = sim::bench::link(&args.out, args.quick, args.endpoint.as_deref())?;
            let endpoint = args.endpoint.as_deref().unwrap_or("tcp/127.0.0.1:17600 (started here)");
            println!("{}", sim::bench::link_table(&rows, endpoint));
        }
        BenchWhat::Models => {
            let dir = args.models.clone().unwrap_or_else(sim::learned::default_models_dir);
            if args.per_op {
                let rows = sim::bench::models_per_op(&args.out, &dir, args.quick)?;
                println!("{}", sim::bench::models_profile_table(&rows));
            } else {
                let rows = sim::bench::models(&args.out, &dir, args.against.as_deref(), args.threads, args.quick)?;
                println!("{}", sim::bench::models_table(&rows));
            }
        }
        BenchWhat::Closed => {
            let rows = sim::bench::closed(
                &args.out,
                args.quick,
                args.learned,
                &["office_sweep", "wall_door_right"],
            )?;
            println!("{}", sim::bench::closed_table(&rows));
        }
    }
    Ok(())
}

/// 0 written, 1 interrupted (the dataset says it is incomplete), 2 bad input.
fn dataset(args: &DatasetArgs) -> Result<u8> {
    let spec = sim::dataset::DatasetSpec::from_file(&args.spec)?;
    let stop = Arc::new(AtomicBool::new(false));
    {
        let stop = Arc::clone(&stop);
        let _ = ctrlc::set_handler(move || {
            if stop.swap(true, Ordering::SeqCst) {
                std::process::exit(130);
            }
        });
    }
    let progress = !args.quiet && std::io::stderr().is_terminal();
    let m = match sim::dataset::generate(&spec, &args.out, args.resume, progress, &stop) {
        Ok(m) => m,
        Err(e) if stop.load(Ordering::SeqCst) => {
            eprintln!("{e:#}");
            return Ok(1);
        }
        Err(e) => return Err(e),
    };
    println!(
        "dataset `{}`: {} frames ({:?}) in {:.1} s ({:.1} frames/s) -> {}",
        m.name,
        m.frames_written,
        m.frames_per_split,
        m.seconds,
        m.frames_written as f64 / m.seconds.max(1e-9),
        args.out.display()
    );
    Ok(0)
}

fn eval(args: &EvalArgs) -> Result<()> {
    let implementation: sim::eval::Implementation = args
        .perception
        .parse()
        .map_err(|e: String| anyhow::anyhow!("--perception {e}"))?;
    let opts = sim::eval::EvalOptions {
        dataset: args.dataset.clone(),
        split: args.split.clone(),
        implementation,
        limit: args.limit,
        progress: !args.quiet && std::io::stderr().is_terminal(),
    };
    let report = sim::eval::evaluate(&opts)?;
    println!("{}", report.tables());
    let tag: String = args
        .perception
        .chars()
        .map(|c| if c.is_ascii_alphanumeric() { c } else { '_' })
        .collect();
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| args.dataset.join(format!("eval_{}_{tag}.json", args.split)));
    sim::dump::write_atomic(&out, &serde_json::to_vec_pretty(&report)?)?;
    println!("written {}", out.display());
    Ok(())
}

/// The closed loop renders a frame and then waits for it before anything else
/// can happen, so Mesa llvmpipe's rasterizer threads only add hand-offs: at
/// camera resolutions waking them costs more than sharing the pixels saves
/// (see ARCHITECTURE.md, "Performance"). Closed-loop commands therefore
/// rasterize on the calling thread unless the user set `LP_NUM_THREADS`.
/// Other adapters ignore the variable.
fn rasterize_on_calling_thread(cli: &Cli) {
    let closed_loop = match &cli.command {
        None | Some(Command::Run(_)) => true,
        Some(Command::Bench(b)) => matches!(b.what, BenchWhat::Closed | BenchWhat::Record),
        _ => false,
    };
    if closed_loop && std::env::var_os("LP_NUM_THREADS").is_none() {
        // SAFETY: called first thing in `main`, while this process has one thread.
        #[allow(unsafe_code)]
        unsafe {
            std::env::set_var("LP_NUM_THREADS", "0");
        }
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    if let Some(dir) = &cli.assets
        && let Err(e) = sim::assets::set_from_flag(dir)
    {
        eprintln!("error: {e}");
        return ExitCode::from(2);
    }
    rasterize_on_calling_thread(&cli);
    let lib = match &cli.command {
        Some(Command::Run(a)) => a.backend.onnxruntime.clone(),
        Some(Command::Eval(a)) => a.backend.onnxruntime.clone(),
        Some(Command::Bench(a)) => a.backend.onnxruntime.clone(),
        Some(Command::Study(a)) => a.run.backend.onnxruntime.clone(),
        None => cli.run.backend.onnxruntime.clone(),
        _ => None,
    };
    let backend = match &lib {
        Some(p) => sim::learned::use_onnxruntime(p),
        None => sim::learned::backend_from_env(),
    };
    if let Err(e) = backend {
        eprintln!("error: {e}");
        return ExitCode::from(2);
    }
    let result = match &cli.command {
        Some(Command::Render(a)) => render(a).map(|_| 0),
        Some(Command::Run(a)) => run(a),
        Some(Command::Bench(a)) => bench(a).map(|_| 0),
        Some(Command::Dataset(a)) => dataset(a),
        Some(Command::Eval(a)) => eval(a).map(|_| 0),
        Some(Command::Study(a)) => study(a, cli.assets.as_ref()),
        None => run(&cli.run),
    };
    match result {
        Ok(code) => ExitCode::from(code),
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(2)
        }
    }
}
