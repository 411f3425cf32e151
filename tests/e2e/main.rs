//! End-to-end tests of slk's public APIs, one binary with a module per area.

mod alloc_count;
mod channel;
mod core;
mod experiment;
mod firmware;
mod fleet;
mod sim;
