//! The salvage dialect's message and command ids collide with nothing in `common.xml`,
//! `ardupilotmega.xml` or what they include, as shipped in the mavlink crate's package.

use mavlink_bindgen::parser::{self, MavProfile};
use protocols::mavlink::{SALVAGE_COMMANDS, SALVAGE_TELEMETRY_ID, UPSTREAM_XML_DIR};
use std::collections::{BTreeMap, BTreeSet, HashSet};
use std::fs;
use std::path::{Path, PathBuf};

/// A scratch folder with the upstream XML and our salvage.xml side by side (it includes
/// common.xml by a relative name).
fn definitions() -> PathBuf {
    let dir = std::env::temp_dir().join(format!("salvage-mavlink-ids-{}", std::process::id()));
    fs::create_dir_all(&dir).unwrap();
    for entry in fs::read_dir(UPSTREAM_XML_DIR).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "xml") {
            fs::copy(&path, dir.join(path.file_name().unwrap())).unwrap();
        }
    }
    let ours = Path::new(env!("CARGO_MANIFEST_DIR")).join("mavlink/salvage.xml");
    fs::copy(ours, dir.join("salvage.xml")).unwrap();
    dir
}

fn profile(dir: &Path, file: &str) -> MavProfile {
    parser::parse_profile(dir, Path::new(file), &mut HashSet::new())
        .unwrap_or_else(|e| panic!("{file}: {e}"))
}

fn message_ids(p: &MavProfile) -> BTreeMap<u32, String> {
    p.messages
        .values()
        .map(|m| (m.id, m.name.clone()))
        .collect()
}

fn command_ids(p: &MavProfile) -> BTreeMap<u64, String> {
    p.enums["MavCmd"]
        .entries
        .iter()
        .map(|e| {
            (
                e.value.expect("MAV_CMD values are explicit"),
                e.name.clone(),
            )
        })
        .collect()
}

#[test]
fn salvage_ids_are_free_in_common_and_ardupilotmega() {
    let dir = definitions();
    let salvage = profile(&dir, "salvage.xml");
    let common = profile(&dir, "common.xml");
    let apm = profile(&dir, "ardupilotmega.xml");
    fs::remove_dir_all(&dir).ok();

    // Messages salvage.xml adds to what it includes.
    let ours: BTreeMap<u32, String> = message_ids(&salvage)
        .into_iter()
        .filter(|(id, _)| !message_ids(&common).contains_key(id))
        .collect();
    assert_eq!(
        ours,
        BTreeMap::from([(SALVAGE_TELEMETRY_ID, "SALVAGE_TELEMETRY".to_string())])
    );
    for (id, name) in &ours {
        for (dialect, p) in [("common", &common), ("ardupilotmega", &apm)] {
            let theirs = message_ids(p);
            assert!(
                !theirs.contains_key(id),
                "{name} id {id} is {} in {dialect}",
                theirs[id]
            );
            assert!(
                !p.messages.contains_key(name),
                "{name} is a message name in {dialect}"
            );
        }
        assert!(*id > 255, "MAVLink 2 only: outside the crowded v1 range");
    }

    // Commands it adds to MAV_CMD.
    let ours: BTreeSet<u64> = command_ids(&salvage)
        .into_keys()
        .filter(|v| !command_ids(&common).contains_key(v))
        .collect();
    let expected: BTreeSet<u64> = SALVAGE_COMMANDS.iter().map(|&c| u64::from(c)).collect();
    assert_eq!(ours, expected);
    for (dialect, p) in [("common", &common), ("ardupilotmega", &apm)] {
        let theirs = command_ids(p);
        for v in &ours {
            assert!(
                !theirs.contains_key(v),
                "command {v} is {} in {dialect}",
                theirs[v]
            );
        }
    }

    // Its enums are new names too.
    // The parser keys enums by their Rust (PascalCase) names.
    for name in ["SalvagePhase", "SalvageAlarm"] {
        assert!(salvage.enums.contains_key(name));
        assert!(
            !apm.enums.contains_key(name),
            "{name} exists in ardupilotmega"
        );
    }
}
