//! Fuzz target: the mcap reader, then the grid (`vrft_fuzz::read_then_grid`; tests/mutants.rs reads
//! the same seed corpus).
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| vrft_fuzz::read_then_grid(data, vrft::log::Format::Mcap));
