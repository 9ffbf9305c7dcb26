//! `fivebar kinematics ik|fk|jacobian` and `fivebar manipulability`.

use crate::plot::robot::{self as figures, Figure4Options};
use crate::robot::kinematics::{self, AssemblyMode, Geometry, Joints, WorkingMode};
use crate::robot::manipulability::{self, Ellipse};
use crate::robot::profile::Profile;
use anyhow::{bail, Context};
use serde::Serialize;
use std::path::{Path, PathBuf};

/// Exact five-bar kinematics at one pose.
#[derive(clap::Args, Debug)]
#[command(after_help = "Examples:
  fivebar kinematics ik --x 0 --y -0.30
  fivebar kinematics fk --theta1 -2.57723 --theta4 -0.56437 --json
  fivebar kinematics jacobian --x 0.1 --y -0.3 --links 0.18,0.28,0.28,0.18,0.14,0.06 --working-mode=-+")]
pub struct KinematicsArgs {
    #[command(subcommand)]
    pub command: KinematicsCommand,
}

/// The kinematics subcommands.
#[derive(clap::Subcommand, Debug)]
pub enum KinematicsCommand {
    /// Inverse kinematics: all four joint angles for an end-effector position.
    #[command(after_help = "Example: fivebar kinematics ik --x 0 --y -0.30 --json")]
    Ik(PointArgs),
    /// Forward kinematics: end-effector position for the two motor angles.
    #[command(
        after_help = "Example: fivebar kinematics fk --theta1 -2.57723 --theta4 -0.56437 --assembly-mode=-"
    )]
    Fk(AnglesArgs),
    /// Exact Jacobian J = A^-1 B, its inverse, singular values and ellipses.
    #[command(after_help = "Example: fivebar kinematics jacobian --x 0.1 --y -0.3")]
    Jacobian(PointArgs),
}

/// The robot's link lengths, shared by every kinematics command.
#[derive(clap::Args, Debug)]
pub struct GeometryArgs {
    /// Link lengths L1,L2,L3,L4,L5,L6 in metres (default: the paper profile,
    /// 0.18,0.28,0.28,0.18,0.14,0.06).
    #[arg(
        long,
        value_delimiter = ',',
        value_name = "L1,L2,L3,L4,L5,L6",
        conflicts_with = "profile"
    )]
    pub links: Option<Vec<f64>>,
    /// Take the link lengths from a simulator profile (TOML) instead.
    #[arg(long, value_name = "FILE")]
    pub profile: Option<PathBuf>,
}

impl GeometryArgs {
    /// The geometry these arguments name (default: the paper profile's).
    fn geometry(&self) -> anyhow::Result<Geometry> {
        geometry(self.links.as_deref(), self.profile.as_deref())
    }
}

/// Options every kinematics command shares.
#[derive(clap::Args, Debug)]
pub struct CommonArgs {
    #[command(flatten)]
    pub geometry: GeometryArgs,
    /// Print one JSON object instead of text.
    #[arg(long)]
    pub json: bool,
}

/// A task-space pose.
#[derive(clap::Args, Debug)]
pub struct PointArgs {
    /// End-effector x (m).
    #[arg(long, allow_negative_numbers = true)]
    pub x: f64,
    /// End-effector y (m); the workspace is below the motors, y < 0.
    #[arg(long, allow_negative_numbers = true)]
    pub y: f64,
    /// Working mode: signs s1 s2 (`-+` = elbows out, `+-`, `--`, `++`) or
    /// elbows-out, elbows-in, left, right. Write `--working-mode=-+`.
    #[arg(long, default_value = "-+", allow_hyphen_values = true)]
    pub working_mode: WorkingMode,
    /// Require this assembly mode (sign of sin(t5 - t2): `+` or `-`); error if the
    /// pose is in the other one.
    #[arg(long, allow_hyphen_values = true)]
    pub assembly_mode: Option<AssemblyMode>,
    #[command(flatten)]
    pub common: CommonArgs,
}

/// A joint-space pose.
#[derive(clap::Args, Debug)]
pub struct AnglesArgs {
    /// Left motor angle theta1 (rad, absolute from +x, counter-clockwise).
    #[arg(long, allow_negative_numbers = true)]
    pub theta1: f64,
    /// Right motor angle theta4 (rad).
    #[arg(long, allow_negative_numbers = true)]
    pub theta4: f64,
    /// Assembly mode: sign of sin(t5 - t2), `-` (the paper robot) or `+`.
    #[arg(long, default_value = "-", allow_hyphen_values = true)]
    pub assembly_mode: AssemblyMode,
    #[command(flatten)]
    pub common: CommonArgs,
}

/// Figure 4 of the paper and manipulability maps.
#[derive(clap::Args, Debug)]
#[command(after_help = "Example: fivebar manipulability --out figures/
Writes fig4_force_ellipses{,_paper_approx}.{svg,png} and
manipulability_map{,_paper_approx}.{svg,png}.")]
pub struct ManipulabilityArgs {
    /// Output directory (created if missing).
    #[arg(long)]
    pub out: PathBuf,
    #[command(flatten)]
    pub geometry: GeometryArgs,
    /// Working mode (as for `kinematics ik`).
    #[arg(long, default_value = "-+", allow_hyphen_values = true)]
    pub working_mode: WorkingMode,
    /// Assembly mode the robot is in; poses in the other one are greyed out.
    #[arg(long, default_value = "-", allow_hyphen_values = true)]
    pub assembly_mode: AssemblyMode,
    /// Spacing of the ellipse grid (m).
    #[arg(long, default_value_t = 0.03)]
    pub ellipse_step: f64,
    /// Cell size of the w colour map (m).
    #[arg(long, default_value_t = 0.004)]
    pub map_step: f64,
}

/// The geometry from `--links`, else `--profile`, else the paper profile (the one
/// place its lengths are defined).
fn geometry(links: Option<&[f64]>, profile: Option<&Path>) -> anyhow::Result<Geometry> {
    match (links, profile) {
        (Some(links), _) => {
            let [l1, l2, l3, l4, l5, l6] = links else {
                bail!(
                    "--links needs six lengths L1,L2,L3,L4,L5,L6, got {}",
                    links.len()
                );
            };
            Geometry::new(*l1, *l2, *l3, *l4, *l5, *l6).context("--links")
        }
        (None, Some(path)) => {
            let p = Profile::from_toml_file(path).context("reading the simulator profile")?;
            let g = p.kinematic_geometry();
            g.validate()
                .with_context(|| format!("geometry in {}", path.display()))?;
            Ok(g)
        }
        (None, None) => Ok(Profile::paper().kinematic_geometry()),
    }
}

/// What `kinematics --json` prints (angles rad, lengths m).
#[derive(Serialize, Debug)]
pub struct PoseReport {
    pub links: Geometry,
    pub working_mode: String,
    pub assembly_mode: String,
    pub x: f64,
    pub y: f64,
    pub theta1: f64,
    pub theta2: f64,
    pub theta4: f64,
    pub theta5: f64,
    /// Exact J = A^-1 B, Pdot = J (theta1dot, theta4dot), m/rad.
    pub jacobian: [[f64; 2]; 2],
    /// det J, signed (m^2/rad^2).
    pub det_j: f64,
    /// Yoshikawa manipulability |det J|.
    pub w: f64,
    /// J^-1 (rad/m); null at a serial singularity.
    pub inverse_jacobian: Option<[[f64; 2]; 2]>,
    pub singular_values: [f64; 2],
    pub velocity_ellipse: Ellipse,
    pub force_ellipse: Option<Ellipse>,
    pub kappa_parallel: f64,
    pub kappa_serial: f64,
}

/// Everything about one pose; errors at a parallel singularity.
pub fn report(g: &Geometry, p: [f64; 2], q: &Joints) -> anyhow::Result<PoseReport> {
    let m = manipulability::at_joints(g, q)
        .with_context(|| format!("Jacobian at ({}, {}) m", p[0], p[1]))?;
    Ok(PoseReport {
        links: *g,
        working_mode: WorkingMode::of(q).to_string(),
        assembly_mode: AssemblyMode::of(q).to_string(),
        x: p[0],
        y: p[1],
        theta1: q.t1,
        theta2: q.t2,
        theta4: q.t4,
        theta5: q.t5,
        jacobian: m.jacobian,
        det_j: kinematics::det_j(g, q)?,
        w: m.w,
        inverse_jacobian: kinematics::inverse_jacobian(g, q).ok(),
        singular_values: m.sigma,
        velocity_ellipse: m.velocity,
        force_ellipse: m.force,
        kappa_parallel: m.kappa_parallel,
        kappa_serial: m.kappa_serial,
    })
}

fn deg(r: f64) -> f64 {
    r.to_degrees()
}

fn matrix(m: &[[f64; 2]; 2]) -> String {
    format!(
        "[[{:+.6}, {:+.6}], [{:+.6}, {:+.6}]]",
        m[0][0], m[0][1], m[1][0], m[1][1]
    )
}

/// The human-readable report, one quantity per line.
fn text(r: &PoseReport, full: bool) -> String {
    let mut s = String::new();
    let mut line = |l: String| {
        s.push_str(&l);
        s.push('\n');
    };
    line(format!(
        "working mode {}, assembly mode {}",
        r.working_mode, r.assembly_mode
    ));
    line(format!("x = {:+.6} m, y = {:+.6} m", r.x, r.y));
    for (name, v) in [
        ("theta1", r.theta1),
        ("theta2", r.theta2),
        ("theta4", r.theta4),
        ("theta5", r.theta5),
    ] {
        line(format!("{name} = {v:+.6} rad ({:+.3} deg)", deg(v)));
    }
    line(format!("J (m/rad) = {}", matrix(&r.jacobian)));
    line(format!("w = |det J| = {:.6} m^2/rad^2", r.w));
    line(format!(
        "kappa_parallel = |sin(t5 - t2)| = {:.4}, kappa_serial = {:.4}",
        r.kappa_parallel, r.kappa_serial
    ));
    if full {
        match &r.inverse_jacobian {
            Some(ji) => line(format!("J^-1 (rad/m) = {}", matrix(ji))),
            None => line("J^-1: singular (a leg is straight or folded)".to_string()),
        }
        line(format!(
            "singular values = {:.6}, {:.6} m/rad",
            r.singular_values[0], r.singular_values[1]
        ));
        let v = r.velocity_ellipse;
        line(format!(
            "velocity ellipse: semi-axes {:.6}, {:.6} m/s per rad/s, major at {:+.2} deg",
            v.major,
            v.minor,
            deg(v.angle)
        ));
        match r.force_ellipse {
            Some(f) => line(format!(
                "force ellipse: semi-axes {:.4}, {:.4} N per N m, major at {:+.2} deg",
                f.major,
                f.minor,
                deg(f.angle)
            )),
            None => line("force ellipse: degenerate (J rank deficient)".to_string()),
        }
    }
    s
}

fn emit(r: &PoseReport, json: bool, full: bool) -> anyhow::Result<()> {
    let out = if json {
        serde_json::to_string(r)? + "\n"
    } else {
        text(r, full)
    };
    write_stdout(&out)
}

/// Writes to stdout; a closed pipe (`| head`) is not an error.
fn write_stdout(s: &str) -> anyhow::Result<()> {
    use std::io::Write;
    match std::io::stdout().lock().write_all(s.as_bytes()) {
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => Ok(()),
        r => r.context("writing to stdout"),
    }
}

/// Runs `fivebar kinematics ...`.
pub fn run(args: KinematicsArgs) -> anyhow::Result<()> {
    match args.command {
        KinematicsCommand::Ik(a) => point(a, false),
        KinematicsCommand::Jacobian(a) => point(a, true),
        KinematicsCommand::Fk(a) => {
            let g = a.common.geometry.geometry()?;
            let (p, q) = kinematics::forward(&g, a.theta1, a.theta4, a.assembly_mode)
                .with_context(|| {
                    format!("forward kinematics, assembly mode {}", a.assembly_mode)
                })?;
            emit(&report(&g, p, &q)?, a.common.json, true)
        }
    }
}

fn point(a: PointArgs, full: bool) -> anyhow::Result<()> {
    let g = a.common.geometry.geometry()?;
    let p = [a.x, a.y];
    let q = kinematics::inverse(&g, p, a.working_mode)
        .with_context(|| format!("inverse kinematics, working mode {}", a.working_mode))?;
    if let Some(want) = a.assembly_mode {
        let got = AssemblyMode::of(&q);
        if got != want {
            bail!(
                "({}, {}) m in working mode {} is in assembly mode {got}, not {want}",
                a.x,
                a.y,
                a.working_mode
            );
        }
    }
    emit(&report(&g, p, &q)?, a.common.json, full)
}

/// Runs `fivebar manipulability --out DIR`.
pub(crate) fn run_manipulability(args: ManipulabilityArgs) -> anyhow::Result<()> {
    let g = args.geometry.geometry()?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let opts = Figure4Options {
        ellipse_step: args.ellipse_step,
        map_step: args.map_step,
        working_mode: args.working_mode,
        assembly_mode: args.assembly_mode,
        ..Figure4Options::default()
    };
    let written = figures::write_figure4(&g, &opts, &args.out)
        .with_context(|| format!("writing figures into {}", args.out.display()))?;
    let listing: String = written
        .iter()
        .map(|p| format!("wrote {}\n", p.display()))
        .collect();
    write_stdout(&listing)
}
