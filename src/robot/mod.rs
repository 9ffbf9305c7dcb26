//! The robot: exact five-bar kinematics, manipulability, dynamics, sensors and the
//! simulated experiment.
