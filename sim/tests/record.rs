//! `sim run --record` and `--live`: recording leaves the run unchanged; a
//! killed run leaves a recording marked incomplete and readable up to its
//! last flush; a WebSocket client of `--live` is advertised every channel
//! and receives messages on each.

use std::collections::BTreeMap;
use std::net::TcpListener;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn sim() -> Command {
    Command::new(env!("CARGO_BIN_EXE_sim"))
}

fn fresh(name: &str) -> PathBuf {
    let p = repo().join("target/test-runs/record").join(name);
    let _ = std::fs::remove_dir_all(&p);
    p
}

fn run(scenario: &str, out: &Path, extra: &[&str]) {
    let o = sim()
        .arg(repo().join("scenarios").join(scenario))
        .arg("--out")
        .arg(out)
        .args(["--quiet", "--frames", "none"])
        .args(extra)
        .output()
        .expect("runs");
    assert!(
        o.status.code().is_some_and(|c| c <= 1),
        "{scenario}: {:?}\n{}",
        o.status,
        String::from_utf8_lossy(&o.stderr)
    );
}

fn report_without_timing(dir: &Path) -> String {
    let text = std::fs::read_to_string(dir.join("report.json")).expect("report");
    let mut v: serde_json::Value = serde_json::from_str(&text).expect("json");
    v.as_object_mut().expect("object").remove("timing");
    serde_json::to_string_pretty(&v).expect("json")
}

fn recording(dir: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("recording.json")).expect("recording.json")).expect("json")
}

#[test]
fn recording_leaves_the_run_unchanged() {
    let (plain, recorded) = (fresh("plain"), fresh("recorded"));
    run("office_sweep.toml", &plain, &["--time-limit", "15"]);
    run("office_sweep.toml", &recorded, &["--time-limit", "15", "--record"]);
    assert_eq!(report_without_timing(&plain), report_without_timing(&recorded));
    assert_eq!(
        std::fs::read(plain.join("trajectory.csv")).expect("csv"),
        std::fs::read(recorded.join("trajectory.csv")).expect("csv")
    );
    assert!(!plain.join("run.mcap").exists());
    let r = recording(&recorded);
    assert_eq!(r["complete"], true);
    let frames = std::fs::read_to_string(recorded.join("trajectory.csv"))
        .expect("csv")
        .lines()
        .count()
        - 1;
    assert_eq!(r["messages"]["/camera/image"], frames);
    assert!(r["messages"]["/navigator/map"].as_u64().is_some_and(|n| n >= 10), "{r}");
    // The file is whole: an indexed reader finds its summary.
    let bytes = std::fs::read(recorded.join("run.mcap")).expect("mcap");
    let summary = mcap::Summary::read(&bytes).expect("readable").expect("has a summary");
    let topics: Vec<&str> = summary.channels.values().map(|c| c.topic.as_str()).collect();
    for t in [
        "/camera/image",
        "/camera/depth",
        "/tf",
        "/scene",
        "/navigator/map",
        "/log",
        "/metrics",
    ] {
        assert!(topics.contains(&t), "{t} in {topics:?}");
    }
}

#[test]
fn a_killed_recording_is_marked_incomplete_and_readable_up_to_its_last_flush() {
    let out = fresh("killed");
    let mut child = sim()
        .arg(repo().join("scenarios/office_sweep.toml"))
        .arg("--out")
        .arg(&out)
        .args(["--quiet", "--frames", "none", "--record"])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("starts");
    let mcap = out.join("run.mcap");
    let t0 = Instant::now();
    // Past a few flushes (every 5 simulated seconds).
    while std::fs::metadata(&mcap).map(|m| m.len()).unwrap_or(0) < 8 << 20 {
        assert!(t0.elapsed() < Duration::from_secs(120), "the recording does not grow");
        assert!(
            child.try_wait().expect("waits").is_none(),
            "the run ended before it was killed"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    child.kill().expect("killed");
    let _ = child.wait();
    assert_eq!(recording(&out)["complete"], false, "a cut-short recording says so");
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).expect("report")).expect("json");
    assert_eq!(report["status"], "running");
    let bytes = std::fs::read(&mcap).expect("mcap");
    let mut per_topic: BTreeMap<String, usize> = BTreeMap::new();
    let stream =
        mcap::MessageStream::new_with_options(&bytes, mcap::read::Options::IgnoreEndMagic.into()).expect("header");
    for m in stream {
        match m {
            Ok(m) => *per_topic.entry(m.channel.topic.clone()).or_default() += 1,
            // Where the last chunk was cut.
            Err(_) => break,
        }
    }
    let images = per_topic.get("/camera/image").copied().unwrap_or(0);
    assert!(images >= 50, "messages read before the cut: {per_topic:?}");
}

fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .expect("a free port")
}

#[test]
fn the_live_view_advertises_every_channel_and_sends_on_each() {
    use tungstenite::Message;
    use tungstenite::client::IntoClientRequest;
    let port = free_port();
    let out = fresh("live");
    let child = sim()
        .arg(repo().join("scenarios/office_sweep.toml"))
        .arg("--out")
        .arg(&out)
        .args(["--quiet", "--frames", "none", "--time-limit", "20", "--speed", "4"])
        .args(["--live", &format!("127.0.0.1:{port}")])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("starts");
    let t0 = Instant::now();
    let mut socket = loop {
        let mut req = format!("ws://127.0.0.1:{port}").into_client_request().expect("request");
        req.headers_mut()
            .insert("Sec-WebSocket-Protocol", "foxglove.sdk.v1".parse().expect("header"));
        match tungstenite::connect(req) {
            Ok((s, _)) => break s,
            Err(_) if t0.elapsed() < Duration::from_secs(30) => std::thread::sleep(Duration::from_millis(100)),
            Err(e) => panic!("no live server on port {port}: {e}"),
        }
    };
    let mut topics: BTreeMap<u64, String> = BTreeMap::new();
    let mut got: BTreeMap<String, usize> = BTreeMap::new();
    let mut server_name = String::new();
    while t0.elapsed() < Duration::from_secs(60) {
        let msg = match socket.read() {
            Ok(m) => m,
            Err(_) => break,
        };
        match msg {
            Message::Text(text) => {
                let v: serde_json::Value = serde_json::from_str(text.as_str()).expect("json");
                match v["op"].as_str() {
                    Some("serverInfo") => server_name = v["name"].as_str().unwrap_or_default().to_string(),
                    Some("advertise") => {
                        let mut subs = Vec::new();
                        for c in v["channels"].as_array().into_iter().flatten() {
                            let id = c["id"].as_u64().expect("channel id");
                            let topic = c["topic"].as_str().expect("topic").to_string();
                            if topics.insert(id, topic).is_none() {
                                subs.push(serde_json::json!({ "id": id, "channelId": id }));
                            }
                        }
                        let sub = serde_json::json!({ "op": "subscribe", "subscriptions": subs });
                        socket.send(Message::text(sub.to_string())).expect("subscribe");
                    }
                    _ => {}
                }
            }
            // Message data: opcode 1, subscription id (u32 LE), log time (u64 LE), payload.
            Message::Binary(b) if b.first() == Some(&1) && b.len() >= 13 => {
                let sub = u32::from_le_bytes([b[1], b[2], b[3], b[4]]);
                if let Some(t) = topics.get(&u64::from(sub)) {
                    *got.entry(t.clone()).or_default() += 1;
                }
            }
            Message::Close(_) => break,
            _ => {}
        }
        if !topics.is_empty() && topics.values().all(|t| got.contains_key(t)) {
            break;
        }
    }
    let _ = socket.close(None);
    let status = child.wait_with_output().expect("ends");
    assert!(status.status.code().is_some_and(|c| c <= 1), "{:?}", status);
    assert_eq!(server_name, "cleanbot sim");
    for t in [
        "/camera/image",
        "/camera/depth",
        "/tf",
        "/scene",
        "/navigator/map",
        "/metrics",
        "/log",
    ] {
        assert!(topics.values().any(|x| x == t), "{t} advertised: {topics:?}");
    }
    for t in topics.values() {
        assert!(got.get(t).is_some_and(|n| *n > 0), "nothing received on {t}: {got:?}");
    }
    // Served live, the run is still the run.
    let plain = fresh("live_plain");
    run("office_sweep.toml", &plain, &["--time-limit", "20"]);
    assert_eq!(report_without_timing(&plain), report_without_timing(&out));
}

#[test]
fn the_shipped_layout_shows_only_recorded_topics() {
    let out = fresh("layout");
    run("office_sweep.toml", &out, &["--time-limit", "3", "--record"]);
    let recorded: Vec<String> = recording(&out)["messages"]
        .as_object()
        .expect("counts")
        .keys()
        .cloned()
        .collect();
    let layout: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(repo().join("assets/foxglove/cleanbot.json")).expect("layout"))
            .expect("json");
    fn topics(v: &serde_json::Value, out: &mut Vec<String>) {
        match v {
            serde_json::Value::String(s) if s.starts_with('/') => out.push(s.split('.').next().unwrap_or(s).into()),
            serde_json::Value::Array(a) => a.iter().for_each(|x| topics(x, out)),
            serde_json::Value::Object(o) => {
                for (k, x) in o {
                    if k.starts_with('/') {
                        out.push(k.clone());
                    }
                    topics(x, out);
                }
            }
            _ => {}
        }
    }
    let mut named = Vec::new();
    topics(&layout["configById"], &mut named);
    assert!(named.len() >= 8, "{named:?}");
    for t in &named {
        assert!(
            recorded.contains(t),
            "the layout shows {t}, which no run records ({recorded:?})"
        );
    }
}

#[test]
fn a_scenario_can_ask_for_its_recording() {
    let dir = fresh("scenario_key");
    std::fs::create_dir_all(&dir).expect("folder");
    let text = std::fs::read_to_string(repo().join("scenarios/wall_door_right.toml")).expect("scenario");
    let world = repo().join("worlds/wall_door.toml");
    let text = text.replace(
        "world = \"../worlds/wall_door.toml\"",
        &format!("world = \"{}\"\nrecord = true", world.display()),
    );
    assert!(
        text.contains("record = true"),
        "the scenario names its world as expected"
    );
    let file = dir.join("recorded.toml");
    std::fs::write(&file, text).expect("write");
    let out = dir.join("out");
    let o = sim()
        .arg(&file)
        .arg("--out")
        .arg(&out)
        .args(["--quiet", "--frames", "none", "--time-limit", "3"])
        .output()
        .expect("runs");
    assert!(
        o.status.code().is_some_and(|c| c <= 1),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert_eq!(recording(&out)["complete"], true);
    assert!(out.join("run.mcap").is_file());
}
