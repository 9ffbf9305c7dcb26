//! The robot: exact five-bar kinematics, manipulability, dynamics, sensors and the
//! simulated experiment.
//!
//! The kinematics are part of the inference path (a model's kinematic head maps a
//! start estimate and the encoder angles to X(t), Y(t)), so they build without the
//! `full` feature; the rest is the simulator's.

#[cfg(feature = "full")]
pub mod dynamics;
#[cfg(feature = "full")]
pub mod experiment;
#[cfg(feature = "full")]
pub mod friction;
pub mod kinematics;
#[cfg(feature = "full")]
pub mod manipulability;
#[cfg(feature = "full")]
pub mod profile;
#[cfg(feature = "full")]
pub mod sensor;
