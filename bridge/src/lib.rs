//! `irle-bridge`'s library part: its typed command line, so the launcher can start bridges.
//! The bridge itself (zenoh on one side, iceoryx2 on the other) is the binary, `main.rs`.
#![warn(missing_docs)]

pub mod cli;
