//! Architecture invariants of the navigator crate, enforced in CI:
//! it never depends on the simulator, the physics engine or the renderer,
//! and does no file, clock, network or process IO.

use std::path::Path;
use std::process::Command;

#[test]
fn navigator_never_depends_on_sim_physics_or_rendering() {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let manifest = Path::new(env!("CARGO_MANIFEST_DIR")).join("Cargo.toml");
    let out = Command::new(cargo)
        .args(["tree", "--manifest-path"])
        .arg(&manifest)
        .args(["-p", "navigator", "-e", "normal", "--prefix", "none", "--offline"])
        .output()
        .expect("cargo tree runs");
    assert!(
        out.status.success(),
        "cargo tree failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let tree = String::from_utf8_lossy(&out.stdout);
    let crates: Vec<&str> = tree.lines().filter_map(|l| l.split_whitespace().next()).collect();
    assert!(crates.contains(&"navigator"), "unexpected cargo tree output:\n{tree}");
    for forbidden in [
        "sim",
        "rapier3d",
        "parry3d",
        "wgpu",
        "wgpu-core",
        "wgpu-hal",
        "image",
        "glow",
        "ash",
        "nalgebra",
    ] {
        assert!(
            !crates.contains(&forbidden),
            "navigator depends on `{forbidden}`:\n{tree}"
        );
    }
}

#[test]
fn navigator_source_does_no_file_clock_or_network_io() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut files = vec![src];
    let mut checked = 0;
    while let Some(p) = files.pop() {
        if p.is_dir() {
            for e in std::fs::read_dir(&p).expect("readable src") {
                files.push(e.expect("entry").path());
            }
            continue;
        }
        if p.extension().is_none_or(|e| e != "rs") {
            continue;
        }
        let text = std::fs::read_to_string(&p).expect("readable");
        for forbidden in [
            "std::fs",
            "std::time",
            "Instant::now",
            "SystemTime",
            "std::net",
            "std::process",
            "std::env",
            "std::thread::sleep",
        ] {
            assert!(!text.contains(forbidden), "{} uses `{forbidden}`", p.display());
        }
        checked += 1;
    }
    assert!(checked > 5);
}
