//! Support crate for the integration tests; the tests live in `tests.rs`.
