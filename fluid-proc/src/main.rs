//! `fluid-proc`: the fluid participant as a process. Started by `clogsim run` (or by hand with
//! `clogsim run --attach`, see docs); it joins the run named by `--run-id`.

use std::process::ExitCode;
use std::time::Duration;

use clap::Parser;
use fluid_proc::participant::{ParticipantOptions, run_participant};
use iceoryx2::prelude::ipc;

/// The clogsim lattice Boltzmann fluid participant.
#[derive(Parser, Debug)]
#[command(version, about)]
struct Args {
    /// Run id to join, as 16 hex digits (printed by `clogsim run`).
    #[arg(long, value_parser = parse_hex)]
    run_id: u64,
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

fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_env("CLOGSIM_LOG")
                .unwrap_or_else(|_| "warn".into()),
        )
        .init();
    iceoryx2::prelude::set_log_level(iceoryx2::prelude::LogLevel::Error);
    let args = Args::parse();
    let opts = ParticipantOptions {
        run_id: args.run_id,
        threads: args.threads,
        coordinator_pid: args.coordinator_pid,
        startup_timeout: Duration::from_secs_f64(args.startup_timeout.max(0.1)),
        cancel: None,
    };
    match run_participant::<ipc::Service>(&opts) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("fluid-proc: {e}");
            ExitCode::FAILURE
        }
    }
}
