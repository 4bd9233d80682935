//! The flight simulator (`vrft sim`): a rigid-body attitude model of an ADAM-0-like quadrotor
//! flown by the controller of METHOD §3, with the identification and doublet experiments.
