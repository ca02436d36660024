//! Every shipped world loads; a corpus of broken worlds each gives its expected error.

use std::path::{Path, PathBuf};

use sim::world::World;

fn files_in(dir: &str) -> Vec<PathBuf> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join(dir);
    let mut out: Vec<PathBuf> = std::fs::read_dir(&root)
        .unwrap_or_else(|e| panic!("read {}: {e}", root.display()))
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .collect();
    out.sort();
    out
}

#[test]
fn every_shipped_world_loads() {
    let worlds = files_in("worlds");
    assert!(worlds.len() >= 7, "expected the shipped worlds, found {worlds:?}");
    for p in worlds {
        for seed in [0, 1, 2] {
            let w = World::from_file(&p, seed).unwrap_or_else(|e| panic!("{e}"));
            assert!(!w.spawns.is_empty(), "{}: no spawn", p.display());
            // Instance ids are dense and classes agree with the objects.
            for (i, info) in w.instances.iter().enumerate() {
                assert_eq!(info.id as usize, i);
            }
            for l in &w.litter {
                assert_eq!(w.instances[l.instance as usize].class.litter_class(), Some(l.class));
            }
        }
    }
}

#[test]
fn litter_scatter_depends_on_seed_only_when_unseeded() {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("worlds/office.toml");
    let a = World::from_file(&p, 1).expect("loads");
    let b = World::from_file(&p, 1).expect("loads");
    let c = World::from_file(&p, 2).expect("loads");
    assert_eq!(a.litter, b.litter);
    assert_ne!(a.litter, c.litter);
    for class in navigator::perception::LitterClass::ALL {
        assert!(a.litter.iter().any(|l| l.class == class), "office has {class:?}");
    }
}

/// Each broken world names its expected field and a phrase of the reason on
/// its first line: `# expect: <field> | <phrase>`.
#[test]
fn broken_worlds_fail_with_their_expected_error() {
    let files = files_in("tests/data/broken_worlds");
    assert!(files.len() >= 12, "corpus too small: {}", files.len());
    for p in files {
        let text = std::fs::read_to_string(&p).expect("readable");
        let first = text.lines().next().unwrap_or_default();
        let spec = first
            .strip_prefix("# expect: ")
            .unwrap_or_else(|| panic!("{}: first line must be `# expect: field | phrase`", p.display()));
        let (field, phrase) = spec.split_once(" | ").expect("`field | phrase`");
        let err = World::from_file(&p, 0)
            .err()
            .unwrap_or_else(|| panic!("{} loaded but should fail", p.display()));
        let msg = err.to_string();
        assert!(
            msg.contains(&p.display().to_string()),
            "{}: message lacks the file: {msg}",
            p.display()
        );
        assert_eq!(
            err.field(),
            Some(field.trim()),
            "{}: wrong field in: {msg}",
            p.display()
        );
        assert!(
            msg.contains(phrase.trim()),
            "{}: expected `{phrase}` in: {msg}",
            p.display()
        );
    }
}
