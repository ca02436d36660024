//! Every loader that reads a user's file or bytes, as one entry point per
//! kind of input taking raw bytes: world files, scenario files (with
//! `--set` overrides), robot specs, dataset specs and model folders. The
//! fuzz targets in `fuzz/` call these, and so does the test that replays
//! `fuzz/corpus/` on the stable toolchain. Each runs the checks `sim` runs
//! on such an input and returns whether it was accepted; none may panic,
//! hang or ask for gigabytes.
//!
//! Relative paths inside a fuzzed scenario resolve against
//! `<built-in>/scenarios/`, so they reach the compiled-in worlds, not the
//! disk.

use std::path::Path;

use navigator::learned::{LearnedDepth, LearnedLitterDetector, LearnedSegmenter, LearnedWallObjectDetector, ModelTask};

use crate::dataset::DatasetSpec;
use crate::learned::ModelSet;
use crate::physics::{PhysicsConfig, RobotSim};
use crate::robot::RobotSpec;
use crate::scenario::Scenario;
use crate::world::World;

/// A world file: validation, then the solid parts, the render mesh and a
/// physics world with a robot at its first spawn (what a run builds).
pub fn world(bytes: &[u8]) -> bool {
    let Ok(text) = std::str::from_utf8(bytes) else {
        return false;
    };
    let Ok(world) = World::from_str(text, Path::new("fuzz/world.toml"), 1) else {
        return false;
    };
    let _ = crate::scene::world_parts(&world);
    let _ = crate::render::mesh::build_world_mesh(&world);
    if let (Some(spawn), Some(Ok(robot))) = (world.spawns.first(), RobotSpec::builtin("turtlebot2")) {
        let pose = navigator::Pose2::new(f64::from(spawn.x_m), f64::from(spawn.y_m), f64::from(spawn.yaw_rad));
        let mut sim = RobotSim::new(&world, &robot, pose, PhysicsConfig::default(), 1);
        sim.step();
    }
    true
}

/// A scenario file. Leading lines `#set KEY=VALUE` are `--set` overrides.
pub fn scenario(bytes: &[u8]) -> bool {
    let Ok(text) = std::str::from_utf8(bytes) else {
        return false;
    };
    let sets: Vec<String> = text
        .lines()
        .map_while(|l| l.strip_prefix("#set "))
        .map(str::to_string)
        .collect();
    let path = crate::assets::built_in_path("scenarios/fuzz.toml");
    let Ok(mut sc) = Scenario::from_str(text, &path) else {
        return false;
    };
    if !sets.is_empty() {
        match sc.with_overrides(&sets) {
            Ok(s) => sc = s,
            Err(_) => return false,
        }
    }
    let _ = sc.reseeded(sc.seed.wrapping_add(1));
    sc.with_learned_perception().is_ok()
}

/// A robot spec file.
pub fn robot(bytes: &[u8]) -> bool {
    std::str::from_utf8(bytes)
        .ok()
        .is_some_and(|text| RobotSpec::from_str(text, Path::new("fuzz/robot.toml")).is_ok())
}

/// A dataset spec (its world paths resolve against `<built-in>/datasets/`).
pub fn dataset_spec(bytes: &[u8]) -> bool {
    let path = crate::assets::built_in_path("datasets/fuzz.toml");
    std::str::from_utf8(bytes)
        .ok()
        .is_some_and(|text| DatasetSpec::from_str(text, &path).is_ok())
}

/// A model folder: a manifest, a NUL byte, then the bytes of a network file.
/// The manifest goes through the checks `sim` runs (parsing, the sha256 of
/// each listed file); the network bytes are then given to every listed
/// model of a known task regardless of the checksum, to reach the checks of
/// shapes, classes and the ONNX parser too.
pub fn model_folder(bytes: &[u8]) -> bool {
    let split = bytes.iter().position(|b| *b == 0).unwrap_or(bytes.len());
    let (manifest, onnx) = (&bytes[..split], bytes.get(split + 1..).unwrap_or_default());
    let Ok(text) = std::str::from_utf8(manifest) else {
        return false;
    };
    let Ok(set) = ModelSet::from_manifest(Path::new("fuzz/models"), text, 1) else {
        return false;
    };
    let mut accepted = false;
    for spec in &set.manifest.models {
        let path = set.dir.join(&spec.file);
        let verified = ModelSet::verify(spec, onnx, &path).is_ok();
        let built = match spec.task {
            ModelTask::LitterDetector => LearnedLitterDetector::new(spec, onnx, 1).is_ok(),
            ModelTask::WallObjectDetector => LearnedWallObjectDetector::new(spec, onnx, 1).is_ok(),
            ModelTask::Segmenter => LearnedSegmenter::new(spec, onnx, 1).is_ok(),
            ModelTask::Depth => LearnedDepth::new(spec, onnx, 1).is_ok(),
        };
        accepted |= verified && built;
    }
    accepted
}

/// An entry point: takes a user's bytes, says whether they were accepted.
pub type Entry = fn(&[u8]) -> bool;

/// The entry points by name, as the fuzz targets and `fuzz/corpus/` name them.
pub const TARGETS: &[(&str, Entry)] = &[
    ("world", world),
    ("scenario", scenario),
    ("robot", robot),
    ("dataset_spec", dataset_spec),
    ("model_folder", model_folder),
];

#[cfg(test)]
mod tests {
    use super::*;

    fn shipped(path: &str) -> Vec<u8> {
        let root = crate::assets::source_tree().expect("tests run in the checkout");
        std::fs::read(root.join(path)).expect("shipped file")
    }

    #[test]
    fn shipped_files_are_accepted_and_garbage_is_not() {
        assert!(world(&shipped("worlds/office.toml")));
        assert!(scenario(&shipped("scenarios/default.toml")));
        assert!(robot(&shipped("assets/robots/hsr.toml")));
        for t in TARGETS {
            assert!(!(t.1)(b"\xff\xfe garbage = [[["), "{} accepted garbage", t.0);
        }
    }

    #[test]
    fn a_shipped_network_with_its_manifest_entry_is_accepted() {
        let manifest: serde_json::Value =
            serde_json::from_slice(&shipped("assets/models/manifest.json")).expect("manifest");
        let entry = manifest["models"]
            .as_array()
            .and_then(|m| m.iter().find(|m| m["name"] == "litter_ssd"))
            .expect("litter_ssd listed");
        let mut input = serde_json::to_vec(&serde_json::json!({ "models": [entry] })).expect("json");
        input.push(0);
        input.extend(shipped("assets/models/litter_ssd.onnx"));
        assert!(model_folder(&input));
        let n = input.len();
        input.truncate(n - 1000);
        assert!(!model_folder(&input), "a truncated network must be refused");
    }
}
