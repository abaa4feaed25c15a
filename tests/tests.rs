//! irle's integration tests, in one binary: `in_memory` drives the libraries in this process,
//! `cli` runs the `irle` binary as a user would.

mod cli;
mod harness;
mod in_memory;
