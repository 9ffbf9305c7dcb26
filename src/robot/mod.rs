//! The robot: exact five-bar kinematics, manipulability, dynamics, sensors and the
//! simulated experiment.

pub mod dynamics;
pub mod experiment;
pub mod figures;
pub mod friction;
pub mod kinematics;
pub mod manipulability;
pub mod profile;
pub mod sensor;
pub mod trial_figures;
