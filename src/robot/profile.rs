//! The simulator profile: every physical and protocol parameter of the simulated
//! experiment, read from TOML (`fixtures/profiles/paper.toml` is the default and
//! documents each field with its unit). Unknown keys are rejected and every value
//! is checked, so a typo or a negative mass is an error naming the field.

use crate::provenance::{fnv1a64, ProfileStamp};
use crate::robot::kinematics::{AssemblyMode, Geometry, WorkingMode};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The default profile text, compiled in.
pub const PAPER_TOML: &str = include_str!("../../fixtures/profiles/paper.toml");

/// Errors reading or checking a profile.
#[derive(Debug, thiserror::Error)]
pub enum ProfileError {
    /// The file could not be read.
    #[error(transparent)]
    Io(#[from] crate::fsio::FileError),
    /// The TOML is malformed, has an unknown key or a missing one.
    #[error("profile {source_name}: {message}")]
    Parse {
        source_name: String,
        message: String,
    },
    /// A value is out of its physical range.
    #[error("profile field {field} = {value}: {reason}")]
    Invalid {
        field: &'static str,
        value: f64,
        reason: &'static str,
    },
    /// A mode name is not recognised.
    #[error("profile field {field}: {message}")]
    Mode {
        field: &'static str,
        message: String,
    },
    /// A value of the named profile text or file failed its check
    /// ([`ProfileError::Invalid`] or [`ProfileError::Mode`] as the source).
    #[error("profile {source_name}")]
    Check {
        source_name: String,
        source: Box<ProfileError>,
    },
}

impl ProfileError {
    /// The error itself, or the failed check inside [`ProfileError::Check`].
    pub fn innermost(&self) -> &ProfileError {
        match self {
            ProfileError::Check { source, .. } => source.innermost(),
            e => e,
        }
    }
}

/// Link lengths and the kinematic branches. See the TOML for the meaning.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GeometryProfile {
    /// Left proximal link, m.
    pub l1_m: f64,
    /// Left distal link, m.
    pub l2_m: f64,
    /// Right distal link, m.
    pub l3_m: f64,
    /// Right proximal link, m.
    pub l4_m: f64,
    /// Motor spacing, m.
    pub l5_m: f64,
    /// Platform joint spacing, m.
    pub l6_m: f64,
    /// IK branch "s1s2", e.g. "-+" (elbows out).
    pub working_mode: String,
    /// FK branch "+" or "-" (sign of sin(t5 - t2)).
    pub assembly_mode: String,
}

/// Masses and inertias of the rigid bodies.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BodiesProfile {
    /// Each proximal link, kg.
    pub proximal_mass_kg: f64,
    /// Centre of mass of a proximal link, fraction of its length from the motor.
    pub proximal_com_fraction: f64,
    /// Inertia of a proximal link about its centre of mass, kg m^2.
    pub proximal_inertia_kg_m2: f64,
    /// Each distal link with its parallelogram bar, kg.
    pub distal_mass_kg: f64,
    /// Centre of mass of a distal link, fraction of its length from the elbow.
    pub distal_com_fraction: f64,
    /// Inertia of a distal link about its centre of mass, kg m^2.
    pub distal_inertia_kg_m2: f64,
    /// Platform plus the robot side of the force sensor, kg.
    pub platform_mass_kg: f64,
}

/// The payload on the force sensor's spring-damper.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PayloadProfile {
    /// Payload plus tool side of the sensor, kg (0 = none).
    pub mass_kg: f64,
    /// Natural frequency of the payload on the sensor, Hz.
    pub sensor_mode_hz: f64,
    /// Damping ratio of that mode.
    pub sensor_damping_ratio: f64,
    /// Payload-table friction coefficient (0 = carried).
    pub table_friction_coefficient: f64,
    /// Regularisation speed of the table friction, m/s.
    pub table_friction_speed_m_s: f64,
}

/// Gravity switch.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EnvironmentProfile {
    /// Whether gravity acts in the plane of motion (along -y).
    pub gravity_in_plane: bool,
    /// Gravitational acceleration, m/s^2.
    pub gravity_m_s2: f64,
}

/// Motors and reducers.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DriveProfile {
    /// Gear ratio N.
    pub gear_ratio: f64,
    /// Reducer efficiency eta.
    pub efficiency: f64,
    /// Whether the drive divides the command by eta (nominal link torque = T).
    pub efficiency_compensated: bool,
    /// Rotor inertia, kg m^2 (motor side).
    pub rotor_inertia_kg_m2: f64,
    /// Gear input inertia, kg m^2 (motor side).
    pub gear_inertia_kg_m2: f64,
    /// Command torque T at the output side, N m.
    pub command_torque_nm: f64,
    /// Per-trial torque gain standard deviation.
    pub torque_gain_sigma: f64,
    /// Rated motor torque, N m (motor side).
    pub rated_motor_torque_nm: f64,
    /// Ripple amplitude as a fraction of the rated motor torque.
    pub ripple_fraction: f64,
    /// Ripple periods per motor revolution.
    pub ripple_periods_per_rev: f64,
}

/// Joint friction at the link side.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FrictionProfile {
    /// Coulomb torque of the left joint, N m.
    pub coulomb_left_nm: f64,
    /// Coulomb torque of the right joint, N m.
    pub coulomb_right_nm: f64,
    /// Per-trial relative standard deviation of each Coulomb torque.
    pub coulomb_sigma: f64,
    /// Stiction / Coulomb ratio.
    pub stiction_ratio: f64,
    /// Stribeck speed w_s, rad/s.
    pub stribeck_speed_rad_s: f64,
    /// tanh regularisation speed w_0, rad/s.
    pub tanh_speed_rad_s: f64,
    /// Viscous coefficient, N m s/rad.
    pub viscous_nm_s_rad: f64,
}

/// The 2-axis force sensor's signal chain.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ForceSensorProfile {
    /// Cross-talk coefficient between the axes.
    pub cross_talk: f64,
    /// Anti-alias filter cut-off, Hz.
    pub filter_cutoff_hz: f64,
    /// White noise per sample, N RMS.
    pub noise_rms_n: f64,
    /// Per-trial bias standard deviation, N.
    pub bias_sigma_n: f64,
    /// ADC resolution, bits.
    pub bits: u32,
    /// ADC range +-range, N.
    pub range_n: f64,
}

/// The incremental encoders.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EncoderProfile {
    /// Resolution: 2^bits counts per motor revolution.
    pub bits_per_motor_rev: u32,
}

/// The trial protocol and the integrator.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrialProfile {
    /// Length of a trial, s.
    pub duration_s: f64,
    /// Recording rate, Hz.
    pub record_rate_hz: f64,
    /// Fixed RK4 step rate, Hz.
    pub integration_rate_hz: f64,
    /// RK4 substeps per integration step while a joint is slower than
    /// `substep_below_speed_rad_s` (the friction's stiff region).
    pub substeps: u32,
    /// Joint speed below which the substeps are used, rad/s.
    pub substep_below_speed_rad_s: f64,
    /// Initial position error per axis, mm (standard deviation).
    pub start_sigma_mm: f64,
}

/// The singularity watchdog's margins.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WatchdogProfile {
    /// Minimum |sin(t5 - t2)|.
    pub min_parallel_sin: f64,
    /// Minimum |sin(t2 - t1)| and |sin(t5 - t4)|.
    pub min_serial_sin: f64,
}

/// A whole simulator profile. Field docs with units are in `paper.toml`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Profile {
    /// The profile's name ("paper" for the default), recorded with its data.
    pub name: String,
    /// Its revision (the paper profile's: `src/doc/SIMULATOR.md` section "Revisions").
    pub revision: u32,
    pub geometry: GeometryProfile,
    pub bodies: BodiesProfile,
    pub payload: PayloadProfile,
    pub environment: EnvironmentProfile,
    pub drive: DriveProfile,
    pub friction: FrictionProfile,
    pub force_sensor: ForceSensorProfile,
    pub encoder: EncoderProfile,
    pub trial: TrialProfile,
    pub watchdog: WatchdogProfile,
}

/// Checks fields of one profile section in order, each with its rule
/// ([`positive`], [`non_negative`], [`fraction`]), naming each as
/// `section.field`; returns the first failure.
macro_rules! fields {
    ($s:expr, $section:literal: $($rule:ident $field:ident),+ $(,)?) => {
        $( $rule(concat!($section, ".", stringify!($field)), $s.$field)?; )+
    };
}

fn check(
    field: &'static str,
    value: f64,
    ok: bool,
    reason: &'static str,
) -> Result<(), ProfileError> {
    if value.is_finite() && ok {
        Ok(())
    } else {
        Err(ProfileError::Invalid {
            field,
            value,
            reason,
        })
    }
}

fn positive(field: &'static str, value: f64) -> Result<(), ProfileError> {
    check(field, value, value > 0.0, "must be positive and finite")
}

fn non_negative(field: &'static str, value: f64) -> Result<(), ProfileError> {
    check(
        field,
        value,
        value >= 0.0,
        "must be non-negative and finite",
    )
}

fn fraction(field: &'static str, value: f64) -> Result<(), ProfileError> {
    check(
        field,
        value,
        (0.0..=1.0).contains(&value),
        "must lie in [0, 1]",
    )
}

impl Profile {
    /// The default "paper" profile (`fixtures/profiles/paper.toml`, compiled in).
    pub fn paper() -> Profile {
        // The embedded text is part of the build and checked by a unit test, so
        // failing here is a build defect, not a user error.
        Profile::from_toml_str(PAPER_TOML, "paper.toml (embedded)")
            .expect("embedded paper profile is valid")
    }

    /// Parses and validates a profile from TOML text; `source_name` names it in errors.
    pub fn from_toml_str(text: &str, source_name: &str) -> Result<Profile, ProfileError> {
        let p: Profile = toml::from_str(text).map_err(|e| ProfileError::Parse {
            source_name: source_name.to_string(),
            message: e.to_string(),
        })?;
        p.validate().map_err(|e| ProfileError::Check {
            source_name: source_name.to_string(),
            source: Box::new(e),
        })?;
        Ok(p)
    }

    /// Reads, parses and validates a profile file.
    pub fn from_toml_file(path: &Path) -> Result<Profile, ProfileError> {
        let bytes = crate::fsio::read(path)?;
        let text = String::from_utf8(bytes).map_err(|e| ProfileError::Parse {
            source_name: path.display().to_string(),
            message: format!("not UTF-8: {e}"),
        })?;
        Profile::from_toml_str(&text, &PathBuf::from(path).display().to_string())
    }

    /// The profile as TOML (all fields, no comments), as stored in data-set metadata.
    pub(crate) fn to_toml(&self) -> String {
        // Serialising plain structs of numbers, bools and strings cannot fail.
        toml::to_string(self).unwrap_or_default()
    }

    /// The name, revision and a hash of every value but those two: what data
    /// sets, model files and reports record of the profile.
    pub fn stamp(&self) -> ProfileStamp {
        let mut values = self.clone();
        values.name.clear();
        values.revision = 0;
        ProfileStamp {
            name: self.name.clone(),
            revision: self.revision,
            hash: format!("{:016x}", fnv1a64(values.to_toml().as_bytes())),
        }
    }

    /// The link lengths as a kinematics [`Geometry`].
    pub fn kinematic_geometry(&self) -> Geometry {
        let g = &self.geometry;
        Geometry {
            l1: g.l1_m,
            l2: g.l2_m,
            l3: g.l3_m,
            l4: g.l4_m,
            l5: g.l5_m,
            l6: g.l6_m,
        }
    }

    /// The IK branch.
    pub fn working_mode(&self) -> Result<WorkingMode, ProfileError> {
        self.geometry
            .working_mode
            .parse()
            .map_err(
                |e: crate::robot::kinematics::ModeParseError| ProfileError::Mode {
                    field: "geometry.working_mode",
                    message: e.to_string(),
                },
            )
    }

    /// The FK branch.
    pub fn assembly_mode(&self) -> Result<AssemblyMode, ProfileError> {
        self.geometry.assembly_mode.parse().map_err(
            |e: crate::robot::kinematics::ModeParseError| ProfileError::Mode {
                field: "geometry.assembly_mode",
                message: e.to_string(),
            },
        )
    }

    /// Checks every value against its physical range.
    pub fn validate(&self) -> Result<(), ProfileError> {
        if self.name.trim().is_empty() || self.name.chars().any(char::is_control) {
            return Err(ProfileError::Mode {
                field: "name",
                message: format!(
                    "{:?}: a profile needs a printable, non-empty name",
                    self.name
                ),
            });
        }
        fields!(self.geometry, "geometry": positive l1_m, positive l2_m, positive l3_m,
            positive l4_m, positive l5_m, positive l6_m);
        self.working_mode()?;
        self.assembly_mode()?;
        fields!(self.bodies, "bodies":
            positive proximal_mass_kg, fraction proximal_com_fraction,
            non_negative proximal_inertia_kg_m2,
            positive distal_mass_kg, fraction distal_com_fraction,
            non_negative distal_inertia_kg_m2,
            positive platform_mass_kg);
        fields!(self.payload, "payload":
            non_negative mass_kg, positive sensor_mode_hz, non_negative sensor_damping_ratio,
            non_negative table_friction_coefficient, positive table_friction_speed_m_s);
        fields!(self.environment, "environment": non_negative gravity_m_s2);
        let d = &self.drive;
        positive("drive.gear_ratio", d.gear_ratio)?;
        check(
            "drive.efficiency",
            d.efficiency,
            d.efficiency > 0.0 && d.efficiency <= 1.0,
            "must lie in (0, 1]",
        )?;
        fields!(self.drive, "drive":
            non_negative rotor_inertia_kg_m2, non_negative gear_inertia_kg_m2,
            non_negative command_torque_nm, non_negative torque_gain_sigma,
            non_negative rated_motor_torque_nm, non_negative ripple_fraction,
            non_negative ripple_periods_per_rev);
        fields!(self.friction, "friction":
            non_negative coulomb_left_nm, non_negative coulomb_right_nm,
            non_negative coulomb_sigma, non_negative stiction_ratio,
            positive stribeck_speed_rad_s, positive tanh_speed_rad_s,
            non_negative viscous_nm_s_rad);
        let s = &self.force_sensor;
        fields!(s, "force_sensor":
            non_negative cross_talk, positive filter_cutoff_hz,
            non_negative noise_rms_n, non_negative bias_sigma_n);
        check(
            "force_sensor.bits",
            s.bits as f64,
            (2..=32).contains(&s.bits),
            "must lie in 2..=32",
        )?;
        positive("force_sensor.range_n", s.range_n)?;
        let eb = self.encoder.bits_per_motor_rev;
        check(
            "encoder.bits_per_motor_rev",
            eb as f64,
            (1..=40).contains(&eb),
            "must lie in 1..=40",
        )?;
        let t = &self.trial;
        fields!(t, "trial":
            positive duration_s, positive record_rate_hz, positive integration_rate_hz);
        let ratio = t.integration_rate_hz / t.record_rate_hz;
        check(
            "trial.integration_rate_hz",
            t.integration_rate_hz,
            ratio >= 1.0 && (ratio - ratio.round()).abs() < 1e-9,
            "must be a whole multiple of trial.record_rate_hz",
        )?;
        check(
            "trial.substeps",
            t.substeps as f64,
            t.substeps >= 1,
            "must be at least 1",
        )?;
        fields!(t, "trial":
            non_negative substep_below_speed_rad_s, non_negative start_sigma_mm);
        fields!(self.watchdog, "watchdog":
            fraction min_parallel_sin, fraction min_serial_sin);
        Ok(())
    }

    /// Recorded samples per trial: round(duration x record rate).
    pub fn samples_per_trial(&self) -> usize {
        (self.trial.duration_s * self.trial.record_rate_hz).round() as usize
    }

    /// Integration steps between two recorded samples.
    pub(crate) fn steps_per_sample(&self) -> usize {
        (self.trial.integration_rate_hz / self.trial.record_rate_hz).round() as usize
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper_profile_parses_with_the_documented_values() {
        let p = Profile::paper();
        assert_eq!(p.geometry.l1_m, 0.18);
        assert_eq!(p.payload.mass_kg, 1.6);
        assert_eq!((p.name.as_str(), p.revision), ("paper", 2));
        assert_eq!(p.drive.command_torque_nm, 2.0);
        assert_eq!(p.trial.duration_s, 0.15);
        assert_eq!(p.samples_per_trial(), 150);
        assert_eq!(p.steps_per_sample(), 10);
        // The inertias are the uniform-rod values m L^2 / 12.
        assert!((p.bodies.proximal_inertia_kg_m2 - 0.6 * 0.18 * 0.18 / 12.0).abs() < 1e-15);
        assert!((p.bodies.distal_inertia_kg_m2 - 0.5 * 0.28 * 0.28 / 12.0).abs() < 1e-15);
        let back = Profile::from_toml_str(&p.to_toml(), "round trip").unwrap();
        assert_eq!(back, p);
    }

    #[test]
    fn the_stamp_hashes_the_values_not_the_name() {
        let p = Profile::paper();
        let s = p.stamp();
        assert_eq!(
            (s.name.as_str(), s.revision, s.hash.len()),
            ("paper", 2, 16)
        );
        assert_eq!(s, Profile::paper().stamp(), "the hash is stable");
        let mut renamed = p.clone();
        renamed.name = "copy".into();
        renamed.revision = 9;
        assert_eq!(renamed.stamp().hash, s.hash);
        let mut edited = p.clone();
        edited.payload.mass_kg = 3.2;
        assert_ne!(edited.stamp().hash, s.hash);
        assert_eq!(edited.stamp().name, "paper");
    }

    #[test]
    fn unknown_keys_and_bad_values_are_named() {
        let bad = |from: &str, to: &str| {
            Profile::from_toml_str(&PAPER_TOML.replace(from, to), "x.toml").unwrap_err()
        };
        let e = bad("mass_kg = 1.6", "mass_kg = 1.6\nmas_kg = 2.0").to_string();
        assert!(e.contains("mas_kg") && e.contains("x.toml"), "{e}");
        // The innermost error's kind and the field it names.
        let named = |e: &ProfileError| match e.innermost() {
            ProfileError::Invalid { field, .. } => ("invalid", *field),
            ProfileError::Mode { field, .. } => ("mode", *field),
            _ => ("other", ""),
        };
        let e = bad("l2_m = 0.28", "l2_m = -0.28");
        assert!(e.to_string().contains("x.toml"), "{e}");
        assert_eq!(named(&e), ("invalid", "geometry.l2_m"), "{e}");
        let e = bad("platform_mass_kg = 0.6", "platform_mass_kg = 0.0");
        assert_eq!(named(&e), ("invalid", "bodies.platform_mass_kg"), "{e}");
        let e = bad("name = \"paper\"", "name = \" \"");
        assert_eq!(named(&e), ("mode", "name"), "{e}");
        let e = bad("revision = 2\n", "");
        assert!(e.to_string().contains("revision"), "{e}");
        let e = bad("working_mode = \"-+\"", "working_mode = \"up\"");
        assert_eq!(named(&e), ("mode", "geometry.working_mode"), "{e}");
    }
}
