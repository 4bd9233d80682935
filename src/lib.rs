//! vrft: closed-loop Virtual Reference Feedback Tuning of multirotor attitude controllers from
//! flight logs (Zangarini et al., CEAS Aeronautical Journal 2020).
//!
//! The pipeline runs one way:
//!
//! ```text
//! log (tlog, ulg, bin, mcap, csv) → signals (canonical channels on a uniform grid)
//!     → window (excitation windows, doublets) → vrft (inner then outer loop) → report
//! ```
//!
//! ```no_run
//! use std::path::Path;
//! let rec = vrft::signals::csv::read_path(Path::new("flight.csv")).unwrap();
//! let opts = vrft::vrft::TuneOptions::default();
//! let result = vrft::vrft::tune(&rec.signals, &opts).unwrap();
//! println!("{:?}", result.gains);
//! ```

pub mod evaluate;
pub mod inspect;
pub mod log;
mod parallel;
pub mod pipeline;
pub mod predict;
pub mod report;
pub mod signals;
pub mod sim;
pub mod units;
pub mod validate;
pub mod vrft;
pub mod warning;
pub mod window;

pub use warning::Warning;
