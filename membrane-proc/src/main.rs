//! `membrane-proc`: the membrane participant. Its coupling to the fluid arrives with issue 4;
//! today it builds and describes capsule meshes (`membrane-proc mesh`).

use anyhow::Result;
use clap::{Parser, Subcommand};
use membrane_proc::icosphere;

/// The clogsim membrane participant.
#[derive(Parser, Debug)]
#[command(version, about)]
struct Args {
    #[command(subcommand)]
    command: Cmd,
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

fn main() -> Result<()> {
    match Args::parse().command {
        Cmd::Mesh { level, radius } => {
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
