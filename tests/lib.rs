//! The support library of irle's integration tests: the benchmarks ([`bench`]), shared by the
//! `irle-bench` binary and the smoke runs of the test suite (`bench_smoke`); the tests
//! themselves live in `tests.rs`.

pub mod bench;
