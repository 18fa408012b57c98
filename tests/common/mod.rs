//! Helpers shared by the integration tests.

/// Reports a missing peer or data file: skips the test (returns) normally, fails when
/// `OPENVO_REQUIRE_PEERS` is set (as `tests/run_all.sh` and CI do), so CI never skips silently.
pub fn skip(why: &str) {
    if std::env::var_os("OPENVO_REQUIRE_PEERS").is_some() {
        panic!("required peer missing: {why}");
    }
    eprintln!("SKIPPED: {why}");
}
