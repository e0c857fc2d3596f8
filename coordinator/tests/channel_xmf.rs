//! channel.xmf read with VTK's XDMF reader (`vtkXdmfReader`, behind ParaView's "Xdmf Reader"),
//! a reader we did not write: the paper's channel at D/d = 1.25 gives a collection of the walls
//! (4 quadrilaterals: x and y are bounded, z is periodic) and the constriction (2 hexahedra).

mod common;

use common::{one_test_at_a_time, python_check};
use coordinator::output::{CHANNEL_XMF_NAME, write_channel_xmf};
use protocol::scene::paper_scene;

/// The walls span the box [−½, 49.5] × [−½, 14.5] × [−½, 299.5]; each block is 20 × 15 × 50
/// (x < 20 and x ≥ 30 of W = 50 with D = 10, z ∈ [100, 150)), and VTK's cell volume of each
/// hexahedron must be that: a wrong corner order gives another (or a negative) volume.
const VTK_CHANNEL_CHECK: &str = r#"
import sys
from vtkmodules.vtkIOXdmf2 import vtkXdmfReader
from vtkmodules.vtkFiltersVerdict import vtkCellSizeFilter
from vtkmodules.util.numpy_support import vtk_to_numpy
r = vtkXdmfReader()
r.SetFileName(sys.argv[1])
r.Update()
o = r.GetOutputDataObject(0)
assert o.IsA("vtkMultiBlockDataSet"), o.GetClassName()
names = [o.GetMetaData(i).Get(o.NAME()) for i in range(o.GetNumberOfBlocks())]
assert names == ["walls", "constriction"], names
walls, blocks = o.GetBlock(0), o.GetBlock(1)
assert walls.GetNumberOfCells() == 4 and {walls.GetCellType(i) for i in range(4)} == {9}, "4 VTK_QUAD"
assert walls.GetBounds() == (-0.5, 49.5, -0.5, 14.5, -0.5, 299.5), walls.GetBounds()
assert blocks.GetNumberOfCells() == 2 and {blocks.GetCellType(i) for i in range(2)} == {12}, "2 VTK_HEXAHEDRON"
assert blocks.GetBounds() == (-0.5, 49.5, -0.5, 14.5, 99.5, 149.5), blocks.GetBounds()
for k, (x0, x1) in enumerate([(-0.5, 19.5), (29.5, 49.5)]):
    b = blocks.GetCell(k).GetBounds()
    assert b == (x0, x1, -0.5, 14.5, 99.5, 149.5), (k, b)
size = vtkCellSizeFilter()
size.SetInputData(blocks)
size.Update()
volume = vtk_to_numpy(size.GetOutput().GetCellData().GetArray("Volume"))
assert all(abs(v - 20 * 15 * 50) < 1e-9 for v in volume), volume
print("vtk channel check ok")
"#;

#[test]
fn vtk_xdmf_reader_reads_the_channel() {
    let _guard = one_test_at_a_time();
    let dir = tempfile::tempdir().expect("tempdir");
    let scene = paper_scene(38, 1.25, 0.001, 1, 1).expect("paper scene");
    write_channel_xmf(dir.path(), &scene).expect("channel.xmf");
    let path = dir.path().join(CHANNEL_XMF_NAME);
    python_check(
        "vtk_xdmf_reader_reads_the_channel",
        "vtkmodules.vtkIOXdmf2, vtkmodules.vtkFiltersVerdict, numpy",
        VTK_CHANNEL_CHECK,
        &[path.as_os_str()],
    );
}
