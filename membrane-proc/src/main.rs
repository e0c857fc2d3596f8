//! `membrane-proc`: the membrane participant as a process. Started by `clogsim run` for a scene
//! with capsules, it joins the run named by `--run-id`; `membrane-proc mesh` describes a mesh.

use std::process::ExitCode;
use std::time::Duration;

use anyhow::{Result, bail};
use clap::{Parser, Subcommand};
use iceoryx2::prelude::ipc;
use membrane_proc::icosphere;
use membrane_proc::participant::{ParticipantOptions, run_participant};

/// The clogsim membrane participant (FEM capsules coupled to the fluid by immersed boundaries).
#[derive(Parser, Debug)]
#[command(version, about, args_conflicts_with_subcommands = true)]
struct Args {
    #[command(subcommand)]
    command: Option<Cmd>,
    /// Run id to join, as 16 hex digits (printed by `clogsim run`).
    #[arg(long, value_parser = parse_hex)]
    run_id: Option<u64>,
    /// Compute threads (0 = all cores).
    #[arg(long, default_value_t = 0)]
    threads: usize,
    /// Exit when this process (the coordinator) disappears.
    #[arg(long)]
    coordinator_pid: Option<u32>,
    /// Seconds to wait for the scene before giving up.
    #[arg(long, default_value_t = 60.0)]
    startup_timeout: f64,
}

fn parse_hex(s: &str) -> Result<u64, String> {
    u64::from_str_radix(s.trim_start_matches("0x"), 16)
        .map_err(|e| format!("run id must be hexadecimal: {e}"))
}

#[derive(Subcommand, Debug)]
enum Cmd {
    /// Build an icosphere capsule mesh and print its size, area and volume against the sphere.
    Mesh {
        /// Subdivision level (3 = 1280 triangles, the paper's mesh).
        #[arg(long, default_value_t = 3)]
        level: u32,
        /// Radius r in lattice units.
        #[arg(long, default_value_t = 4.0)]
        radius: f64,
    },
}

fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_env("CLOGSIM_LOG")
                .unwrap_or_else(|_| "warn".into()),
        )
        .init();
    iceoryx2::prelude::set_log_level(iceoryx2::prelude::LogLevel::Error);
    match run(Args::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("membrane-proc: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn run(args: Args) -> Result<()> {
    match args.command {
        None => {
            let Some(run_id) = args.run_id else {
                bail!(
                    "give --run-id HEX to join a run (clogsim run starts this process for you), or a subcommand (see --help)"
                );
            };
            let opts = ParticipantOptions {
                run_id,
                threads: args.threads,
                coordinator_pid: args.coordinator_pid,
                startup_timeout: Duration::from_secs_f64(args.startup_timeout.max(0.1)),
                cancel: None,
            };
            run_participant::<ipc::Service>(&opts)?;
            Ok(())
        }
        Some(Cmd::Mesh { level, radius }) => {
            let m = icosphere(level, radius)?;
            let sphere_area = 4.0 * std::f64::consts::PI * radius * radius;
            let sphere_volume = sphere_area * radius / 3.0;
            println!(
                "icosphere level {level}, r = {radius}: {} nodes, {} triangles, {} edges",
                m.nodes.len(),
                m.triangles.len(),
                m.edge_count()
            );
            println!(
                "  area {:.6} (sphere {:.6}, {:+.3} %), volume {:.6} (sphere {:.6}, {:+.3} %)",
                m.area(),
                sphere_area,
                100.0 * (m.area() / sphere_area - 1.0),
                m.volume(),
                sphere_volume,
                100.0 * (m.volume() / sphere_volume - 1.0)
            );
            Ok(())
        }
    }
}
