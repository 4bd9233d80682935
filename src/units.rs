//! Unit aliases used across vrft, so that signatures say what a number means.

/// Time in seconds (vehicle clock, never re-based to zero).
pub type Seconds = f64;
/// Angle in radians.
pub type Radians = f64;
/// Angular rate in radians per second.
pub type RadPerSec = f64;
/// Frequency in hertz.
pub type Hertz = f64;
