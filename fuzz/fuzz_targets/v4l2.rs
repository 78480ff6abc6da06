#![no_main]
#[path = "../../tests/inputs/mod.rs"]
mod inputs;

libfuzzer_sys::fuzz_target!(|data: &[u8]| inputs::fuzz_one(inputs::Target::V4l2, data));
