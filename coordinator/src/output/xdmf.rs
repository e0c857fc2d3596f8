//! The XDMF 3 sidecar `results.xmf`: describes the field snapshots in `results.h5` as a time
//! series of uniform lattices so that ParaView/VisIt can open them directly.

use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};

use super::OutputError;

/// Writes the XDMF 3 sidecar `path` describing the field snapshots `snapshots` (lattice time
/// steps) stored in the HDF5 file `h5_name` (a path relative to the sidecar's directory) on a
/// lattice of `dims` = `[nx, ny, nz]` nodes.
///
/// The file holds a temporal collection (`GridType="Collection" CollectionType="Temporal"`) of
/// uniform grids, one per snapshot, with `<Time Value="step"/>` in lattice time steps. Each grid is
/// a `3DCoRectMesh` with Dimensions "nz ny nx" and `ORIGIN_DXDYDZ` geometry (origin 0 0 0,
/// spacing 1 1 1 lattice spacing; all triples slowest-to-fastest, z y x). Node-centred attributes:
/// "velocity" (Vector, `h5_name:/fields/step_NNNNNNNNNN/velocity`, Dimensions "nz ny nx 3",
/// lattice spacings per time step) and "density" (Scalar, Dimensions "nz ny nx", lattice density
/// units).
///
/// The text goes to a temporary file in the same directory, which is synced and then renamed
/// over `path`, so a crash leaves either the old sidecar or the new one, never a partial one.
pub fn write_xdmf(
    path: &Path,
    h5_name: &str,
    dims: [usize; 3],
    snapshots: &[u64],
) -> Result<(), OutputError> {
    write_sidecar(path, &xdmf_text(h5_name, dims, snapshots))
}

/// Writes the XDMF document `text` to `path` through a temporary file in the same directory,
/// synced and then renamed over `path`: a crash leaves the old sidecar or the new one, never a
/// partial one (the fields' `results.xmf` and the meshes' `capsules.xmf`).
pub(super) fn write_sidecar(path: &Path, text: &str) -> Result<(), OutputError> {
    let tmp = temp_path(path)?;
    let written = fs::File::create(&tmp)
        .and_then(|mut f| {
            f.write_all(text.as_bytes())?;
            f.sync_all()
        })
        .map_err(OutputError::io(&tmp, "writing the temporary XDMF sidecar"))
        .and_then(|()| {
            fs::rename(&tmp, path).map_err(OutputError::io(
                path,
                "renaming the XDMF sidecar into place",
            ))
        });
    if written.is_err() {
        // Best effort: the error being returned matters more than a stray temporary file.
        let _ = fs::remove_file(&tmp);
    }
    written
}

/// `DIR/.NAME.tmp` for `path` = `DIR/NAME`: same directory, so the rename is atomic.
fn temp_path(path: &Path) -> Result<PathBuf, OutputError> {
    let name = path
        .file_name()
        .ok_or_else(|| OutputError::invalid(path, "XDMF sidecar path has no file name"))?;
    let mut tmp_name = std::ffi::OsString::from(".");
    tmp_name.push(name);
    tmp_name.push(".tmp");
    Ok(path.with_file_name(tmp_name))
}

/// The XDMF 3 document for `snapshots` of a `dims` = `[nx, ny, nz]` lattice stored in `h5_name`.
fn xdmf_text(h5_name: &str, dims: [usize; 3], snapshots: &[u64]) -> String {
    let [nx, ny, nz] = dims;
    let h5 = escape(h5_name);
    let mut s = document_start("fluid", "Temporal");
    for step in snapshots {
        let group = format!("/fields/step_{step:010}");
        s.push_str(&format!(
            r#"      <Grid Name="step_{step:010}" GridType="Uniform">
        <Time Value="{step}"/>
        <Topology TopologyType="3DCoRectMesh" Dimensions="{nz} {ny} {nx}"/>
        <Geometry GeometryType="ORIGIN_DXDYDZ">
          <DataItem Name="Origin" Dimensions="3" NumberType="Float" Precision="8" Format="XML">0 0 0</DataItem>
          <DataItem Name="Spacing" Dimensions="3" NumberType="Float" Precision="8" Format="XML">1 1 1</DataItem>
        </Geometry>
        <Attribute Name="velocity" AttributeType="Vector" Center="Node">
          <DataItem Dimensions="{nz} {ny} {nx} 3" NumberType="Float" Precision="8" Format="HDF">{h5}:{group}/velocity</DataItem>
        </Attribute>
        <Attribute Name="density" AttributeType="Scalar" Center="Node">
          <DataItem Dimensions="{nz} {ny} {nx}" NumberType="Float" Precision="8" Format="HDF">{h5}:{group}/density</DataItem>
        </Attribute>
      </Grid>
"#
        ));
    }
    s.push_str(DOCUMENT_END);
    s
}

/// The start of an XDMF 3 document up to the opening tag of its one outer grid, a collection
/// `name` of `collection_type` ("Temporal" or "Spatial"); [`DOCUMENT_END`] closes it. Shared by
/// results.xmf, capsules.xmf and channel.xmf.
pub(super) fn document_start(name: &str, collection_type: &str) -> String {
    format!(
        concat!(
            "<?xml version=\"1.0\" encoding=\"utf-8\"?>\n",
            "<!DOCTYPE Xdmf SYSTEM \"Xdmf.dtd\" []>\n",
            "<Xdmf xmlns:xi=\"http://www.w3.org/2001/XInclude\" Version=\"3.0\">\n",
            "  <Domain>\n",
            "    <Grid Name=\"{}\" GridType=\"Collection\" CollectionType=\"{}\">\n",
        ),
        name, collection_type
    )
}

/// Closes the document that [`document_start`] began.
pub(super) const DOCUMENT_END: &str = "    </Grid>\n  </Domain>\n</Xdmf>\n";

/// `text` with the XML special characters replaced by entities.
pub(super) fn escape(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    for c in text.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&apos;"),
            c => out.push(c),
        }
    }
    out
}
