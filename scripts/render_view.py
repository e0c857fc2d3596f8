#!/usr/bin/env python3
"""A picture of a run as ParaView would show it, drawn with VTK off screen (no display needed).

Reads DIR/capsules.xmf and DIR/channel.xmf with VTK's XDMF reader (vtkXdmfReader, the reader
behind ParaView's "Xdmf Reader") and renders the capsule meshes at one step, coloured by capsule
id, inside the channel: the constriction blocks solid, the walls translucent. The default camera
looks down the y axis (the x–z plane, flow to the right), as the top view of `clogsim plot`,
in parallel projection, with the capsules' real shapes and shading.

    .venv/bin/python3 scripts/render_view.py DIR [--step STEP] [--out view.png] [--size 1500x300] [--json]

STEP is a step with a capsule mesh (`/capsules/mesh/*` in DIR/results.h5; default the last one).
Runs written before channel.xmf existed (clogsim before 4542597) get one when a clogsim of 4542597
or later resumes them.
With --json it prints {step, capsule_nodes, png, width, height, capsule_pixels}, capsule_pixels
being the share of the picture's pixels that show a capsule (coloured, not the white background
or the grey channel). Needs the VTK of scripts/python-env.sh (`make test` installs it into .venv).
"""

import argparse
import json
import os
import sys


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("dir", help="a clogsim run directory (capsules.xmf, channel.xmf, results.h5)")
    parser.add_argument("--step", type=float, default=None, help="time step of a capsule mesh (default: the last)")
    parser.add_argument("--out", default=None, help="PNG to write (default DIR/view.png)")
    parser.add_argument("--size", default="1500x300", help="picture size WIDTHxHEIGHT in pixels")
    parser.add_argument("--json", action="store_true", help="print what was drawn as one JSON object")
    args = parser.parse_args()
    try:
        import vtkmodules.vtkRenderingOpenGL2  # noqa: F401 (registers the OpenGL back end)
        from vtkmodules.util.numpy_support import vtk_to_numpy
        from vtkmodules.vtkFiltersGeometry import vtkGeometryFilter
        from vtkmodules.vtkCommonExecutionModel import vtkStreamingDemandDrivenPipeline as SDDP
        from vtkmodules.vtkIOImage import vtkPNGWriter
        from vtkmodules.vtkIOXdmf2 import vtkXdmfReader
        from vtkmodules.vtkRenderingCore import (
            vtkActor,
            vtkPolyDataMapper,
            vtkRenderer,
            vtkRenderWindow,
            vtkWindowToImageFilter,
        )
    except ImportError as e:
        print(f"render_view: VTK is missing ({e}); install it with scripts/python-env.sh and run .venv/bin/python3", file=sys.stderr)
        return 2
    try:
        width, height = (int(v) for v in args.size.lower().split("x"))
    except ValueError:
        print(f"render_view: --size {args.size!r} is not WIDTHxHEIGHT, e.g. 1400x500", file=sys.stderr)
        return 2
    if not os.path.isdir(args.dir):
        print(f"render_view: {args.dir} is not a directory (give a run's output directory)", file=sys.stderr)
        return 2
    paths = {name: os.path.join(args.dir, name) for name in ("capsules.xmf", "channel.xmf")}
    for name, path in paths.items():
        if not os.path.isfile(path):
            why = "the run wrote no capsule mesh" if name == "capsules.xmf" else "clogsim 4542597 and later write it at the start of a run or resume"
            print(f"render_view: {path} not found ({why})", file=sys.stderr)
            return 2

    capsules = vtkXdmfReader()
    capsules.SetFileName(paths["capsules.xmf"])
    capsules.UpdateInformation()
    times = capsules.GetOutputInformation(0).Get(SDDP.TIME_STEPS()) or []
    if not times:
        print(f"render_view: {paths['capsules.xmf']} lists no mesh", file=sys.stderr)
        return 2
    step = times[-1] if args.step is None else args.step
    if step not in times:
        print(f"render_view: no capsule mesh at step {step:.0f}; {len(times)} meshes, steps {times[0]:.0f} … {times[-1]:.0f}", file=sys.stderr)
        return 2
    capsules.UpdateTimeStep(step)
    channel = vtkXdmfReader()
    channel.SetFileName(paths["channel.xmf"])
    channel.Update()
    parts = channel.GetOutputDataObject(0)

    renderer = vtkRenderer()
    renderer.SetBackground(1.0, 1.0, 1.0)

    def add(data, colour=None, opacity=1.0, scalar_range=None):
        surface = vtkGeometryFilter()
        surface.SetInputData(data)
        surface.Update()
        mapper = vtkPolyDataMapper()
        mapper.SetInputData(surface.GetOutput())
        if scalar_range is None:
            mapper.ScalarVisibilityOff()
        else:
            mapper.SetScalarRange(*scalar_range)
        actor = vtkActor()
        actor.SetMapper(mapper)
        if colour is not None:
            actor.GetProperty().SetColor(*colour)
        actor.GetProperty().SetOpacity(opacity)
        renderer.AddActor(actor)

    for i in range(parts.GetNumberOfBlocks()):
        name = parts.GetMetaData(i).Get(parts.NAME())
        if name == "walls":
            add(parts.GetBlock(i), (0.6, 0.6, 0.6), 0.15)
        else:
            add(parts.GetBlock(i), (0.3, 0.3, 0.3))
    mesh = capsules.GetOutputDataObject(0)
    ids = mesh.GetPointData().GetArray("capsule")
    add(mesh, scalar_range=ids.GetRange() if ids is not None else None)

    window = vtkRenderWindow()
    window.SetOffScreenRendering(1)
    window.AddRenderer(renderer)
    window.SetSize(width, height)
    bounds = [parts.GetBlock(i).GetBounds() for i in range(parts.GetNumberOfBlocks())]
    x0, y0, z0 = (min(b[2 * a] for b in bounds) for a in range(3))
    x1, y1, z1 = (max(b[2 * a + 1] for b in bounds) for a in range(3))
    camera = renderer.GetActiveCamera()
    camera.SetFocalPoint((x0 + x1) / 2, (y0 + y1) / 2, (z0 + z1) / 2)
    camera.SetPosition((x0 + x1) / 2, y1 + 4 * (z1 - z0), (z0 + z1) / 2)
    camera.SetViewUp(1.0, 0.0, 0.0)
    renderer.ResetCamera()
    # Parallel projection filling the picture with the channel: z across, x up.
    camera.ParallelProjectionOn()
    camera.SetParallelScale(0.52 * max(x1 - x0, (z1 - z0) * height / width))
    window.Render()
    grab = vtkWindowToImageFilter()
    grab.SetInput(window)
    grab.Update()
    out = args.out or os.path.join(args.dir, "view.png")
    writer = vtkPNGWriter()
    writer.SetFileName(out)
    writer.SetInputConnection(grab.GetOutputPort())
    writer.Write()
    rgb = vtk_to_numpy(grab.GetOutput().GetPointData().GetScalars())[:, :3].astype(int)
    spread = rgb.max(axis=1) - rgb.min(axis=1)
    capsule_pixels = float((spread > 40).mean())
    if args.json:
        print(json.dumps({
            "step": int(step),
            "capsule_nodes": mesh.GetNumberOfPoints(),
            "png": out,
            "width": width,
            "height": height,
            "capsule_pixels": capsule_pixels,
        }))
    else:
        print(f"render_view: step {step:.0f} ({mesh.GetNumberOfPoints()} capsule nodes, {100 * capsule_pixels:.1f} % of the pixels) -> {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
