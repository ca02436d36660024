//! Dependency invariants of the node and of the simulator's default build:
//! `cleanbot-node` never depends on the simulator, physics or rendering, and
//! `sim` without its `offload` feature (what `cargo run --bin sim` builds)
//! does not build the Zenoh transport.

use std::path::Path;
use std::process::Command;

fn tree(args: &[&str]) -> Vec<String> {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let manifest = Path::new(env!("CARGO_MANIFEST_DIR")).join("../Cargo.toml");
    let out = Command::new(cargo)
        .args(["tree", "--manifest-path"])
        .arg(&manifest)
        .args(args)
        .args(["-e", "normal", "--prefix", "none", "--offline"])
        .output()
        .expect("cargo tree runs");
    assert!(
        out.status.success(),
        "cargo tree failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .filter_map(|l| l.split_whitespace().next().map(str::to_string))
        .collect()
}

#[test]
fn the_node_never_depends_on_the_simulator() {
    let crates = tree(&["-p", "cleanbot-node"]);
    assert!(
        crates.iter().any(|c| c == "zenoh"),
        "the node's transport is missing: {crates:?}"
    );
    for forbidden in ["sim", "rapier3d", "parry3d", "wgpu", "foxglove"] {
        assert!(
            !crates.iter().any(|c| c == forbidden),
            "cleanbot-node depends on `{forbidden}`"
        );
    }
}

#[test]
fn the_default_sim_build_has_no_transport() {
    let crates = tree(&["-p", "sim"]);
    assert!(crates.iter().any(|c| c == "cleanbot-node"), "{crates:?}");
    assert!(
        !crates.iter().any(|c| c.starts_with("zenoh")),
        "`cargo run --bin sim` would build Zenoh"
    );
    let with = tree(&["-p", "sim", "--features", "sim/offload"]);
    assert!(
        with.iter().any(|c| c == "zenoh"),
        "the offload feature builds no transport"
    );
}
