//! The robot: exact five-bar kinematics, manipulability, dynamics, sensors and the
//! simulated experiment.

pub mod dynamics;
pub mod friction;
pub mod figures;
pub mod kinematics;
pub mod manipulability;
pub mod profile;
pub mod sensor;
pub mod experiment;
pub mod trial_figures;
