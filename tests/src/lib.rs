//! # plan8-tests
//!
//! Cross-crate integration tests (camera ⇄ planner over real ptys, bad inputs, soak). The tests
//! live in `tests/tests/`; this library holds helpers they share.
#![deny(missing_docs)]
