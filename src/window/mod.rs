//! Identification windows (METHOD §4) and doublet segments (METHOD §8): which samples of a
//! record each estimate uses, and why a span was rejected.
