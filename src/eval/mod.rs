//! Evaluation: metrics and `superpose eval` (DESIGN.md sections 3 and 7).

pub mod metrics;
