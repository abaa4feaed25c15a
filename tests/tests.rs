//! irle's integration tests, in one binary: `in_memory` drives the libraries in this process,
//! `cli` runs the `irle` binary as a user would, `multi_process` runs the product's processes
//! over iceoryx2 (each test under its own experiment name), `faults` crashes them mid-run.

mod bench_smoke;
mod bridge;
mod browser;
mod cli;
mod faults;
mod gym;
mod harness;
mod human;
mod in_memory;
mod multi_process;
mod python;
mod robustness;
mod tidy;
mod vertex_free;
