//! Every input of every fuzz corpus (`fuzz/corpus/TARGET/`) replayed through its target's driver
//! (`openvo::fuzzing`): none may panic, and each must give the outcome recorded for it in
//! `tests/fixtures/fuzz_outcomes/TARGET.tsv` (what was decoded, or the class of the error), so a
//! regression input stays fixed and a decoder that starts refusing (or accepting) an input says
//! so here. A corpus file without a recorded outcome, or an outcome without its file, fails too.
//!
//! After a deliberate change of what a decoder accepts, record the outcomes anew with
//! `OPENVO_RECORD_FUZZ_OUTCOMES=1 cargo test --release --test fuzz_corpus` and review the diff.

use std::collections::BTreeMap;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::{Path, PathBuf};

use openvo::fuzzing;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).to_path_buf()
}

fn recorded_path(target: &str) -> PathBuf {
    root().join("tests/fixtures/fuzz_outcomes").join(format!("{target}.tsv"))
}

fn read_recorded(target: &str) -> BTreeMap<String, String> {
    let path = recorded_path(target);
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    text.lines()
        .filter(|l| !l.is_empty())
        .map(|l| {
            let (file, outcome) = l.split_once('\t').unwrap_or_else(|| panic!("{}: bad line '{l}'", path.display()));
            (file.to_string(), outcome.to_string())
        })
        .collect()
}

/// Replays target `name`'s corpus and checks it against (or, when asked, records) the outcomes.
fn replay(name: &str) {
    let mut files: Vec<PathBuf> = std::fs::read_dir(root().join("fuzz/corpus").join(name))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.is_file())
        .collect();
    files.sort();
    assert!(!files.is_empty(), "the {name} corpus is empty");
    let mut outcomes = BTreeMap::new();
    let mut panics = Vec::new();
    for path in &files {
        let file = path.file_name().unwrap().to_string_lossy().into_owned();
        let data = std::fs::read(path).unwrap();
        match catch_unwind(AssertUnwindSafe(|| fuzzing::run(name, &data).expect("a known target"))) {
            Ok(outcome) => {
                outcomes.insert(file, outcome);
            }
            Err(_) => panics.push(file),
        }
    }
    assert!(panics.is_empty(), "{name}: {} inputs panicked: {panics:?}", panics.len());
    if std::env::var_os("OPENVO_RECORD_FUZZ_OUTCOMES").is_some() {
        let text: String = outcomes.iter().map(|(f, o)| format!("{f}\t{o}\n")).collect();
        std::fs::create_dir_all(recorded_path(name).parent().unwrap()).unwrap();
        std::fs::write(recorded_path(name), text).unwrap();
        eprintln!("{name}: recorded {} outcomes", outcomes.len());
        return;
    }
    let recorded = read_recorded(name);
    let mut differences = Vec::new();
    for (file, outcome) in &outcomes {
        match recorded.get(file) {
            Some(r) if r == outcome => {}
            Some(r) => differences.push(format!("{file}: recorded '{r}', now '{outcome}'")),
            None => differences.push(format!("{file}: no recorded outcome (now '{outcome}')")),
        }
    }
    for file in recorded.keys().filter(|f| !outcomes.contains_key(*f)) {
        differences.push(format!("{file}: recorded but not in the corpus"));
    }
    assert!(
        differences.is_empty(),
        "{name}: {} of {} inputs differ from tests/fixtures/fuzz_outcomes/{name}.tsv:\n{}",
        differences.len(),
        files.len(),
        differences.join("\n")
    );
    eprintln!("{name}: all {} inputs as recorded", files.len());
}

#[test]
fn every_corpus_has_a_target_and_a_record() {
    let mut folders: Vec<String> = std::fs::read_dir(root().join("fuzz/corpus"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    folders.sort();
    assert_eq!(folders, fuzzing::TARGETS.to_vec(), "fuzz/corpus/ folders against openvo::fuzzing::TARGETS");
    for name in fuzzing::TARGETS {
        assert!(recorded_path(name).is_file(), "no recorded outcomes for {name}");
        assert!(root().join(format!("fuzz/fuzz_targets/{name}.rs")).is_file(), "no fuzz target {name}");
    }
}

#[test]
fn cdr_camera_info_corpus() {
    replay("cdr_camera_info");
}

#[test]
fn cdr_clock_corpus() {
    replay("cdr_clock");
}

#[test]
fn cdr_compressed_image_corpus() {
    replay("cdr_compressed_image");
}

#[test]
fn cdr_image_corpus() {
    replay("cdr_image");
}

#[test]
fn mcap_bag_corpus() {
    replay("mcap_bag");
}

#[test]
fn params_corpus() {
    replay("params");
}

#[test]
fn video_mp4_corpus() {
    replay("video_mp4");
}
