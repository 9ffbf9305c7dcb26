//! Trials (simulated or a real robot's CSV logs) and everything between a raw
//! trial and a batch of model inputs.

#[cfg(feature = "logs")]
pub mod csv;
pub mod dataset;
pub mod features;
pub mod inputs;
#[cfg(feature = "full")]
pub mod logger;
pub mod normalise;
pub mod resample;
pub mod store;
pub mod timing;
pub mod trial;
