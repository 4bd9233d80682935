//! Closed-loop cascade VRFT (METHOD §2-8): reference models, the inner-loop and outer-loop
//! regressions with the extended instrumental variable, the column-scaled least-squares solve,
//! and the doublet costs.

pub mod controller;

pub use controller::{CascadeController, ControllerClass, Gains};

/// Options of a tuning run (all METHOD defaults).
#[derive(Clone, Debug, Default)]
pub struct TuneOptions {}

/// A tuning result.
#[derive(Clone, Debug)]
pub struct TuneResult {
    /// Tuned gains.
    pub gains: Gains,
}

/// Tunes the cascade.
///
/// # Errors
/// Not yet.
pub fn tune(_s: &crate::signals::Signals, _o: &TuneOptions) -> anyhow::Result<TuneResult> {
    anyhow::bail!("not yet")
}
