//! Runs through the navigator node (`cleanbot-node`, started here as a
//! separate process): lockstep runs equal in-process runs, a killed node
//! stops the robot and a restarted one resumes the run, bad peers are
//! refused while the node keeps serving, and real-time links keep
//! wall-clock pace.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::AtomicBool;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use cleanbot_node::client::{Link, LinkConfig, LinkError};
use cleanbot_node::protocol::{
    self, CameraSetup, DepthSource, ModuleSource, PerceptionSetup, RobotDetections, RobotPerception, Setup, StepResult,
    Topic,
};
use cleanbot_node::wire::{CompressedImage, Header, Message};
use navigator::perception::{SegClass, SegMask};
use navigator::{Frame, RgbImage, WheelEncoders};
use sim::link::{LinkMode, NodeLinkOptions};
use sim::scenario::Scenario;
use sim::scenario::runner::{FramePolicy, RunOptions, robot_model, run};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn node_binary() -> PathBuf {
    let p = Path::new(env!("CARGO_BIN_EXE_sim")).with_file_name("cleanbot-node");
    assert!(
        p.is_file(),
        "{} is missing: build it with `cargo build --release -p cleanbot-node` (cargo test --workspace does)",
        p.display()
    );
    p
}

/// A node process and the lines it logs.
struct Node {
    child: Child,
    log: Arc<Mutex<Vec<String>>>,
}

impl Node {
    fn start(port: u16, extra: &[&str]) -> Node {
        let mut child = Command::new(node_binary())
            .args(["--listen", &format!("tcp/127.0.0.1:{port}")])
            .args(["--models", &root().join("assets/models").to_string_lossy()])
            .args(extra)
            .stderr(Stdio::piped())
            .spawn()
            .expect("the node starts");
        let log = Arc::new(Mutex::new(Vec::new()));
        let stderr = child.stderr.take().expect("piped");
        {
            let log = Arc::clone(&log);
            std::thread::spawn(move || {
                for line in BufReader::new(stderr).lines().map_while(Result::ok) {
                    log.lock().expect("log").push(line);
                }
            });
        }
        let node = Node { child, log };
        assert!(
            node.wait_for("serving namespace", Duration::from_secs(30)),
            "the node did not come up: {:?}",
            node.lines()
        );
        node
    }

    fn lines(&self) -> Vec<String> {
        self.log.lock().expect("log").clone()
    }

    fn wait_for(&self, needle: &str, timeout: Duration) -> bool {
        let until = Instant::now() + timeout;
        while Instant::now() < until {
            if self.lines().iter().any(|l| l.contains(needle)) {
                return true;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        false
    }

    fn kill(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

impl Drop for Node {
    fn drop(&mut self) {
        self.kill();
    }
}

fn scenario(name: &str, time_limit_secs: f64) -> Scenario {
    let mut sc = Scenario::from_file(&root().join("scenarios").join(name)).expect("shipped scenario");
    sc.time_limit_secs = time_limit_secs;
    sc
}

fn options(out: &Path, navigator: Option<NodeLinkOptions>) -> RunOptions {
    RunOptions {
        out_dir: out.to_path_buf(),
        frames: FramePolicy::None,
        raw_frames: false,
        progress: false,
        record: Default::default(),
        navigator,
    }
}

fn link(port: u16) -> NodeLinkOptions {
    NodeLinkOptions::new(&format!("tcp/127.0.0.1:{port}"))
}

/// The report without `timing`, the one block made of wall-clock figures.
fn decided(dir: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(dir.join("report.json")).expect("report");
    let mut v: serde_json::Value = serde_json::from_str(&text).expect("json");
    v.as_object_mut().expect("object").remove("timing");
    v
}

fn out_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("cleanbot_offload_{name}_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

#[test]
fn lockstep_runs_through_the_node_equal_in_process_runs() {
    let port = 17501;
    let _node = Node::start(port, &[]);
    // A sweep on oracle perception (its modules run on the robot side), a
    // wall following, and the default scenario on the networks (the node runs them).
    for (file, secs) in [
        ("dim_room_sweep.toml", 25.0),
        ("wall_pipe_left.toml", 15.0),
        ("default.toml", 6.0),
    ] {
        let sc = scenario(file, secs);
        let (a, b) = (out_dir(&format!("local_{file}")), out_dir(&format!("node_{file}")));
        run(&sc, &options(&a, None), &AtomicBool::new(false)).expect("in process");
        let r = run(&sc, &options(&b, Some(link(port))), &AtomicBool::new(false)).expect("through the node");
        let l = r.timing.link.as_ref().expect("link timing");
        assert_eq!(l.steps_sent, r.frames, "{file}: one step per frame");
        assert_eq!(l.replies, l.steps_sent, "{file}");
        assert!(
            l.image_bytes_mean > 1000.0,
            "{file}: {} image bytes",
            l.image_bytes_mean
        );
        assert_eq!(decided(&a), decided(&b), "{file}: the reports differ");
        for f in ["trajectory.csv", "map.png"] {
            assert_eq!(
                std::fs::read(a.join(f)).expect("local"),
                std::fs::read(b.join(f)).expect("node"),
                "{file}: {f} differs"
            );
        }
    }
}

#[test]
fn a_killed_node_stops_the_robot_and_a_restarted_one_resumes_the_run() {
    let port = 17502;
    let mut node = Node::start(port, &[]);
    let sc = scenario("corridor_long_right.toml", 45.0);
    let watchdog = sc.base.watchdog_secs;
    let out = out_dir("killed");
    let runner = {
        let (sc, out) = (sc.clone(), out.clone());
        let mut l = link(port);
        l.reply_timeout = Duration::from_secs(5);
        std::thread::spawn(move || run(&sc, &options(&out, Some(l)), &AtomicBool::new(false)))
    };
    assert!(
        node.wait_for("wall-following task", Duration::from_secs(30)),
        "{:?}",
        node.lines()
    );
    std::thread::sleep(Duration::from_millis(800));
    node.kill();
    // The robot side now lives at wall-clock pace; the node is away for 2 s.
    std::thread::sleep(Duration::from_secs(2));
    let node = Node::start(port, &[]);
    let report = runner.join().expect("no panic").expect("the run completes");
    let lost = &report.faults.link_lost_secs;
    let resumed = &report.faults.link_resumed_secs;
    assert_eq!(lost.len(), 1, "lost at {lost:?}");
    assert_eq!(resumed.len(), 1, "resumed at {resumed:?}");
    let (lost, resumed) = (lost[0], resumed[0]);
    assert!(resumed > lost + 1.0, "lost {lost}, resumed {resumed}");
    // The base's watchdog stopped the wheels within its time of the last command.
    let stop = report
        .faults
        .watchdog_stops_secs
        .iter()
        .copied()
        .find(|t| *t >= lost - 0.2)
        .expect("a watchdog stop after the loss");
    assert!(stop <= lost + watchdog + 0.15, "lost {lost}, stopped {stop}");
    assert!(report.collisions.is_empty(), "contacts: {:?}", report.collisions);
    // Standing still from the stop (plus braking) until the link is back.
    let csv = std::fs::read_to_string(out.join("trajectory.csv")).expect("trajectory");
    let header: Vec<&str> = csv.lines().next().expect("header").split(',').collect();
    let col = |name: &str| header.iter().position(|c| *c == name).expect(name);
    let (t_col, x_col, y_col) = (col("time_secs"), col("x_m"), col("y_m"));
    let rows: Vec<(f64, f64, f64)> = csv
        .lines()
        .skip(1)
        .map(|l| {
            let v: Vec<f64> = l.split(',').map(|x| x.parse().unwrap_or(f64::NAN)).collect();
            (v[t_col], v[x_col], v[y_col])
        })
        .collect();
    let still: Vec<_> = rows.iter().filter(|r| r.0 > stop + 0.5 && r.0 < resumed).collect();
    assert!(still.len() >= 5, "{} samples while lost", still.len());
    let moved = still
        .windows(2)
        .map(|w| (w[1].1 - w[0].1).hypot(w[1].2 - w[0].2))
        .sum::<f64>();
    assert!(moved < 0.005, "moved {moved} m while the link was lost");
    let after: Vec<_> = rows.iter().filter(|r| r.0 > resumed).collect();
    let travelled = after
        .windows(2)
        .map(|w| (w[1].1 - w[0].1).hypot(w[1].2 - w[0].2))
        .sum::<f64>();
    assert!(travelled > 0.3, "travelled {travelled} m after the node came back");
    drop(node);
}

fn wall_setup(sc: &Scenario, run: &str) -> Setup {
    Setup {
        run: run.into(),
        robot: robot_model(&sc.robot),
        task: sc.task.clone(),
        navigator: sc.navigator,
        camera: CameraSetup {
            width_px: sc.camera.width_px,
            height_px: sc.camera.height_px,
            robot_from_camera: sc.robot.camera.robot_from_camera(sc.camera.pan_rad, sc.camera.tilt_rad),
            has_depth: false,
        },
        perception: PerceptionSetup {
            litter: ModuleSource::None,
            wall_objects: ModuleSource::Robot,
            segmenter: ModuleSource::Robot,
            depth: DepthSource::Robot,
            threads: 1,
        },
    }
}

#[test]
fn bad_peers_are_refused_with_a_reason_and_the_node_keeps_serving() {
    let port = 17503;
    let key_file = out_dir("key");
    std::fs::create_dir_all(&key_file).expect("dir");
    let key_file = key_file.join("key");
    std::fs::write(&key_file, "s3cret\n").expect("key");
    let node = Node::start(
        port,
        &[
            "--key-file",
            &key_file.to_string_lossy(),
            "--max-message-bytes",
            "400000",
        ],
    );
    let sc = scenario("wall_door_right.toml", 1.0);
    let setup = wall_setup(&sc, "bad-peers");
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let open = |key: Option<&str>| {
        let l = Link::open(LinkConfig {
            connect: endpoint.clone(),
            namespace: "cleanbot".into(),
            key: key.map(str::to_string),
        })
        .expect("link");
        assert!(l.wait_for_node(Duration::from_secs(20)));
        l
    };
    // A peer without the key is refused.
    let stranger = open(Some("guess"));
    match stranger.setup(&setup, Duration::from_secs(10)) {
        Err(LinkError::SetupRefused(r)) => assert!(r.contains("unknown key"), "{r}"),
        other => panic!("a setup with the wrong key: {other:?}"),
    }
    let robot = open(Some("s3cret"));
    // Settings out of range are refused as a scenario file would be, naming the field.
    let mut broken = setup.clone();
    broken.navigator.free_space.cell_m = 0.0;
    match robot.setup(&broken, Duration::from_secs(10)) {
        Err(LinkError::SetupRefused(r)) => assert!(r.contains("free_space.cell_m: must be positive"), "{r}"),
        other => panic!("a setup with a zero cell size: {other:?}"),
    }
    robot
        .setup(&setup, Duration::from_secs(10))
        .expect("the key holder is served");

    let (w, h) = (sc.camera.width_px, sc.camera.height_px);
    let intrinsics = sc.robot.camera.intrinsics(w, h);
    let frame = |stamp_secs: f64, w: u32, h: u32| Frame {
        seq: 0,
        stamp_secs,
        rgb: RgbImage::filled(w, h, [120, 110, 100]),
        depth: None,
        intrinsics,
        robot_from_camera: setup.camera.robot_from_camera,
    };
    let perception = |stamp_secs: f64| RobotPerception {
        depth: Some(navigator::DepthImage::filled(w, h, 2.0)),
        segmentation: Some(SegMask::filled(w, h, SegClass::Floor)),
        detections: Some(RobotDetections {
            stamp_nanos: navigator::frame::stamp_nanos(stamp_secs),
            litter: None,
            wall_objects: Some(Vec::new()),
        }),
    };
    let good = |t: f64| {
        protocol::encode_step(
            &frame(t, w, h),
            &perception(t),
            WheelEncoders::default(),
            navigator::frame::stamp_nanos(t),
        )
        .expect("encodes")
    };
    let expect_reply = |t: f64, what: &str| {
        let until = Instant::now() + Duration::from_secs(20);
        while Instant::now() < until {
            if let Some(r) = robot.recv(Duration::from_millis(50))
                && r.answers_nanos == navigator::frame::stamp_nanos(t)
            {
                return r.result;
            }
        }
        panic!("{what}: no reply; node log {:?}", node.lines());
    };
    robot.send(&good(0.1)).expect("send");
    assert!(matches!(expect_reply(0.1, "first step"), StepResult::Stepped(_)));

    // Oversized: an image far above the node's 400 kB limit.
    let mut big = good(0.2);
    let noisy: Vec<u8> = (0..600_000u32)
        .map(|i| (i.wrapping_mul(2_654_435_761) >> 13) as u8)
        .collect();
    for (topic, bytes) in &mut big.messages {
        if *topic == Topic::Image {
            *bytes = CompressedImage {
                header: Header::new(navigator::frame::stamp_nanos(0.2), "camera"),
                format: "png".into(),
                data: noisy.clone(),
            }
            .encode();
        }
    }
    robot.send(&big).expect("send");
    // The image was refused, so the step answers with the last image: not newer.
    let _ = expect_reply(0.2, "oversized image");
    // Truncated CDR.
    let mut cut = good(0.3);
    for (topic, bytes) in &mut cut.messages {
        if *topic == Topic::CameraInfo {
            bytes.truncate(bytes.len() / 2);
        }
    }
    robot.send(&cut).expect("send");
    assert!(matches!(
        expect_reply(0.3, "truncated camera info"),
        StepResult::Refused { .. }
    ));
    // A frame of the wrong size.
    let small = protocol::encode_step(
        &frame(0.4, w / 2, h / 2),
        &RobotPerception::default(),
        WheelEncoders::default(),
        navigator::frame::stamp_nanos(0.4),
    )
    .expect("encodes");
    robot.send(&small).expect("send");
    let _ = expect_reply(0.4, "small frame");
    // Messages under the wrong key.
    stranger.send(&good(0.5)).expect("send");
    // The node still serves the robot.
    robot.send(&good(0.6)).expect("send");
    assert!(matches!(
        expect_reply(0.6, "after the bad peers"),
        StepResult::Stepped(_)
    ));
    for reason in [
        "refused a setup: the peer did not present the configured key",
        "refused camera/image/compressed: 600",
        "above the limit of 400000",
        "truncated (needs",
        "pixels, but the setup's camera is",
        "refused camera/image/compressed: the peer did not present the configured key",
    ] {
        assert!(
            node.wait_for(reason, Duration::from_secs(10)),
            "no `{reason}` in the node's log:\n{}",
            node.lines().join("\n")
        );
    }
}

#[test]
fn a_real_time_link_keeps_wall_clock_pace_and_measures_its_round_trips() {
    let port = 17504;
    let _node = Node::start(port, &[]);
    let sc = scenario("wall_door_right.toml", 3.0);
    let out = out_dir("realtime");
    let mut l = link(port);
    l.mode = LinkMode::RealTime;
    let r = run(&sc, &options(&out, Some(l)), &AtomicBool::new(false)).expect("runs");
    let link = r.timing.link.as_ref().expect("link timing");
    assert_eq!(link.mode, "realtime");
    assert!(link.replies > 20, "{} replies", link.replies);
    assert!(link.round_trip_ms.count > 20 && link.round_trip_ms.median > 0.0);
    // Paced: three simulated seconds take at least (nearly) three wall seconds.
    assert!(r.timing.wall_time_secs > 2.7, "{} s", r.timing.wall_time_secs);
    assert!(r.path_length_m > 0.2, "the robot moved {} m", r.path_length_m);
}
