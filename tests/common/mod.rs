//! Helpers shared by the integration tests.

/// Reports a missing peer or data file: skips the test (returns) normally, fails when
/// `OPENVO_REQUIRE_PEERS` is set (as `tests/run_all.sh` and CI do), so CI never skips silently.
#[allow(dead_code)]
pub fn skip(why: &str) {
    if std::env::var_os("OPENVO_REQUIRE_PEERS").is_some() {
        panic!("required peer missing: {why}");
    }
    eprintln!("SKIPPED: {why}");
}

/// Waits up to `limit` for `child` to exit while reading its piped stdout as it comes: a report
/// larger than the pipe's buffer (64 KiB on Linux) would otherwise block the child on its last
/// write for ever. Returns the exit status and all it printed; past the limit, kills the child
/// and returns `None`.
#[allow(dead_code)]
pub fn wait_with_stdout(
    child: &mut std::process::Child,
    limit: std::time::Duration,
) -> Option<(std::process::ExitStatus, String)> {
    use std::io::Read;
    let mut stdout = child.stdout.take().expect("the child's stdout is piped");
    let reader = std::thread::spawn(move || {
        let mut out = String::new();
        let _ = stdout.read_to_string(&mut out);
        out
    });
    let deadline = std::time::Instant::now() + limit;
    let status = loop {
        if let Some(status) = child.try_wait().expect("poll the child") {
            break Some(status);
        }
        if std::time::Instant::now() > deadline {
            let _ = child.kill();
            let _ = child.wait();
            break None;
        }
        std::thread::sleep(std::time::Duration::from_millis(50));
    };
    let out = reader.join().expect("the stdout reader");
    status.map(|s| (s, out))
}

/// The DDS domains of the tests, one set per test file, none shared: test files (and the tests
/// inside one) may run at the same time, and a node must never hear another test's peer.
#[allow(dead_code)]
pub mod dds_domain {
    /// `tests/ros_node.rs`: one domain per test.
    pub const ROS_NODE: [u16; 7] = [41, 42, 44, 45, 46, 47, 48];
    /// `tests/node_kitti_clip.rs`.
    pub const NODE_KITTI_CLIP: u16 = 43;
    /// `tests/bag_play_node.rs`.
    pub const BAG_PLAY_NODE: u16 = 49;
}

/// Every frame of a synthetic sequence as the pipeline takes it: stamped, with its intrinsics.
#[allow(dead_code)]
pub fn synth_frames(seq: &openvo::synth::Sequence) -> Vec<openvo::core::frame::Frame> {
    (0..seq.len())
        .map(|k| openvo::core::frame::Frame {
            stamp_ns: (seq.stamps[k] * 1e9).round() as i64,
            image: seq.render(k).image,
            camera: Some(seq.camera),
            depth: None,
        })
        .collect()
}
