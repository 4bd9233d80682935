//! Prediction (METHOD §11-§13): the plant model identified from the tuning's windows, the closed
//! loop of a gain set on it (stability, margins, predicted doublets), the choice of the reference
//! models among candidates, and the safety gate a result must pass before it is written.
//! Data flow: `vrft` (gains) → `predict` → `report`.

pub mod choose;
pub mod closed_loop;
pub mod doublets;
pub mod gate;
pub mod judge;
pub mod plant;
pub mod yaw;

pub use choose::{choose, Choice, Grid};
pub use closed_loop::{margins, ClosedLoop, Margins};
pub use doublets::{j_r_interval, predict, AxisPrediction, Prediction};
pub use gate::Check;
pub use plant::{PlantModel, PlantReport};
