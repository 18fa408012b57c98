//! Bytes as a parameter YAML file and as `--ros-args` command lines.
#![no_main]
use libfuzzer_sys::fuzz_target;
use openvo::params::ros_args::parse_node_args;
use openvo::params::yaml::parameters_from_file;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else { return };
    let _ = parameters_from_file("fuzz.yaml", text, "/openvo");
    let args: Vec<&str> = text.split(' ').collect();
    let read = |_: &str| Ok(text.to_string());
    let _ = parse_node_args(&args, &read);
});
