#!/usr/bin/python3
"""Renders a `.vdb` made by `mvis export --to vdb` the way ParaView shows one:
OpenVDB's Python module reads the grids, VTK contours `density` at a level
(default: half the median density of the voxels in the solid) and colours
the isosurface by a second grid (default `defect_scalar`, if present).
The demo's example image; run under xvfb-run where there is no display.

Usage: vdb_preview.py FILE.vdb OUT.png [--color GRID] [--level L] [--size WxH]
"""
import argparse
import sys

import numpy as np
import vtk
from vtk.util.numpy_support import numpy_to_vtk

try:
    import openvdb as vdb
except ImportError:  # Debian 12's python3-openvdb
    import pyopenvdb as vdb


def image(grid, lo, hi, vs):
    a = np.zeros(tuple(h - l + 1 for l, h in zip(lo, hi)), dtype=np.float32)
    grid.copyToArray(a, ijk=lo)
    img = vtk.vtkImageData()
    img.SetDimensions(*a.shape)
    img.SetSpacing(*vs)
    img.SetOrigin(*(l * v for l, v in zip(lo, vs)))
    # VTK's point order is x fastest: numpy (i, j, k) in Fortran order
    arr = numpy_to_vtk(np.ascontiguousarray(a.ravel(order="F")), deep=True)
    arr.SetName(grid.name)
    img.GetPointData().AddArray(arr)
    return img, a


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("vdb")
    ap.add_argument("png")
    ap.add_argument("--color", default="defect_scalar")
    ap.add_argument("--level", type=float, default=0)
    ap.add_argument("--size", default="1024x768")
    a = ap.parse_args()
    grids = {g.name: g for g in vdb.readAll(a.vdb)[0]}
    if "density" not in grids:
        sys.exit(f"vdb_preview: {a.vdb}: no density grid")
    d = grids["density"]
    lo, hi = d.evalActiveVoxelBoundingBox()
    vs = d.transform.voxelSize()
    img, dens = image(d, lo, hi, vs)
    level = a.level or 0.5 * float(np.median(dens[dens > 0.5 * dens.max()]))
    img.GetPointData().SetActiveScalars("density")
    colour = grids.get(a.color)
    if colour is not None:
        cimg, c = image(colour, lo, hi, vs)
        img.GetPointData().AddArray(cimg.GetPointData().GetArray(a.color))
    contour = vtk.vtkFlyingEdges3D()
    contour.SetInputData(img)
    contour.SetValue(0, level)
    contour.ComputeNormalsOn()
    contour.SetInputArrayToProcess(0, 0, 0, vtk.vtkDataObject.FIELD_ASSOCIATION_POINTS, "density")
    contour.Update()
    surf = contour.GetOutput()
    mapper = vtk.vtkPolyDataMapper()
    if colour is not None:
        probe = vtk.vtkProbeFilter()
        probe.SetInputData(surf)
        probe.SetSourceData(img)
        probe.Update()
        mapper.SetInputConnection(probe.GetOutputPort())
        mapper.SetScalarModeToUsePointFieldData()
        mapper.SelectColorArray(a.color)
        rng = (colour.metadata.get("range_min", 0.0), colour.metadata.get("range_max", 1.0))
        mapper.SetScalarRange(rng[0], rng[1] if rng[1] > rng[0] else rng[0] + 1)
        lut = vtk.vtkLookupTable()
        lut.SetHueRange(0.66, 0.0)
        lut.Build()
        mapper.SetLookupTable(lut)
        mapper.ScalarVisibilityOn()
    else:
        mapper.SetInputData(surf)
        mapper.ScalarVisibilityOff()
    actor = vtk.vtkActor()
    actor.SetMapper(mapper)
    ren = vtk.vtkRenderer()
    ren.AddActor(actor)
    ren.SetBackground(1, 1, 1)
    w, h = (int(x) for x in a.size.split("x"))
    win = vtk.vtkRenderWindow()
    win.SetOffScreenRendering(1)
    win.AddRenderer(ren)
    win.SetSize(w, h)
    cam = ren.GetActiveCamera()
    cam.Elevation(-60)
    cam.Azimuth(20)
    cam.SetViewUp(0, 0, 1)
    ren.ResetCamera()
    win.Render()
    grab = vtk.vtkWindowToImageFilter()
    grab.SetInput(win)
    grab.Update()
    out = vtk.vtkPNGWriter()
    out.SetFileName(a.png)
    out.SetInputConnection(grab.GetOutputPort())
    out.Write()
    print(f"{a.png}: density isosurface at {level:.4g} ({surf.GetNumberOfPolys()} triangles)"
          + (f", coloured by {a.color}" if colour is not None else ""))


if __name__ == "__main__":
    main()
