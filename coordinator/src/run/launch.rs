//! Starting the participants: [`Role`] and the process of a role — the scene's `[participants]`
//! program, the built-in one, or (`--attach`) one the user starts by hand.

use std::path::Path;

use protocol::messages::PROTOCOL_VERSION;
use protocol::scene::Scene;

use super::peer::{Peer, find_executable, find_program};
use super::{RunError, RunOptions};

/// Which participant a launcher starts.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    /// The lattice Boltzmann fluid.
    Fluid,
    /// The capsule membranes.
    Membrane,
}

impl Role {
    /// `fluid` or `membrane` (as in `--attach` and `[participants]`).
    pub fn name(self) -> &'static str {
        match self {
            Role::Fluid => "fluid",
            Role::Membrane => "membrane",
        }
    }

    /// The scene's program for this role, if it names one.
    fn program(self, scene: &Scene) -> Option<&Vec<String>> {
        match self {
            Role::Fluid => scene.participants.fluid.as_ref(),
            Role::Membrane => scene.participants.membrane.as_ref(),
        }
    }

    fn executable(self) -> (&'static str, &'static str) {
        match self {
            Role::Fluid => ("fluid-proc", "CLOGSIM_FLUID_PROC"),
            Role::Membrane => ("membrane-proc", "CLOGSIM_MEMBRANE_PROC"),
        }
    }
}

/// Starts the process of `role`: the scene's `[participants]` program or the built-in one,
/// with the standard arguments `args` appended; for a role in `--attach`, starts nothing and
/// tells the user what to run.
pub(super) fn launch_process(
    scene: &Scene,
    opts: &RunOptions,
    role: Role,
    args: &[String],
) -> Result<Peer, RunError> {
    let (builtin, env) = role.executable();
    let field = format!("participants.{}", role.name());
    let (name, exe, mut full_args) = match role.program(scene) {
        Some(command) => {
            let program = command.first().cloned().unwrap_or_default();
            let exe = find_program(&program, &field).map_err(|detail| RunError::Launch {
                peer: program.clone(),
                detail,
            })?;
            let name = Path::new(&program)
                .file_name()
                .map_or(program.clone(), |n| n.to_string_lossy().into_owned());
            (name, exe, command[1..].to_vec())
        }
        None => {
            let exe = find_executable(builtin, env).map_err(|detail| RunError::Launch {
                peer: builtin.into(),
                detail,
            })?;
            // Named after the file started ($CLOGSIM_*_PROC may point at another program).
            let name = exe
                .file_name()
                .map_or_else(|| builtin.to_owned(), |n| n.to_string_lossy().into_owned());
            (name, exe, Vec::new())
        }
    };
    full_args.extend_from_slice(args);
    if opts.attach.contains(&role) {
        let line = std::iter::once(exe.display().to_string())
            .chain(full_args.iter().cloned())
            .collect::<Vec<_>>()
            .join(" ");
        eprintln!(
            "clogsim: waiting up to {:.0} s for the {} participant you start yourself. In another terminal run\n    {line}\n  (or any program that speaks clogsim protocol {PROTOCOL_VERSION} with iceoryx2 {}: docs/PROTOCOL.md)",
            opts.attach_timeout.as_secs_f64(),
            role.name(),
            protocol::messages::ICEORYX2_VERSION,
        );
        return Ok(Peer::attached(&format!("{name} (attached)")));
    }
    Peer::spawn(&name, &exe, &full_args).map_err(|e| RunError::Launch {
        peer: name.clone(),
        detail: format!("{}: {e}", exe.display()),
    })
}
