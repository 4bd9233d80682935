//! Closed-loop cascade VRFT (METHOD §2-8): reference models, the inner-loop and outer-loop
//! regressions with the extended instrumental variable, the column-scaled least-squares solve,
//! and the doublet costs.

pub mod cascade;
mod chunked;
pub mod controller;
pub mod eval;
pub mod intervals;
pub mod reference;
pub mod solver;
mod targets;
pub mod uncertainty;
pub mod yaw;

pub use cascade::{
    tune, CrossTerms, Initial, Instrument, Mode, ReferenceSpec, TuneError, TuneOptions, TuneResult,
    TunedGains,
};
pub use controller::{CascadeController, ControllerClass, Gains, YawGains};
pub use reference::ReferenceModel;
pub use solver::Weight;
