#!/usr/bin/env python3
"""The peer of `mvis render --mode volume-surface --no-surface`: VTK's
vtkUnstructuredGridVolumeRayCastMapper on the same mesh (the tets of an
`mvis export --to vtu` file), the same scalar, colour map (value r g b
opacity-per-A rows, linear), camera and image size. Opacity per unit
distance: vtkVolumeProperty's scalar opacity unit distance is 1 A. Writes
the last frame as PNG and prints JSON: setup_s (first frame), frame_s
(median of the next RUNS frames, the camera nudged and back so each one
re-renders), frames.

Usage (under xvfb-run): vtk_volume_peer.py MESH.vtu SCENE.json OUT.png RUNS
SCENE.json: {"scalar", "entries", "eye", "target", "up", "fov", "width", "height", "background"}
"""
import json
import statistics
import sys
import time

import vtk

vtu, scene_path, out, runs = sys.argv[1], sys.argv[2], sys.argv[3], int(sys.argv[4])
scene = json.load(open(scene_path))
reader = vtk.vtkXMLUnstructuredGridReader()
reader.SetFileName(vtu)
reader.Update()
grid = reader.GetOutput()
# the tets only (the VTU holds the surface triangles too, flagged by the cell array 'surface')
thresh = vtk.vtkThreshold()
thresh.SetInputData(grid)
thresh.SetInputArrayToProcess(0, 0, 0, vtk.vtkDataObject.FIELD_ASSOCIATION_CELLS, "surface")
thresh.SetLowerThreshold(-0.5)
thresh.SetUpperThreshold(0.5)
thresh.Update()
tets = thresh.GetOutput()
tets.GetPointData().SetActiveScalars(scene["scalar"])

color = vtk.vtkColorTransferFunction()
opacity = vtk.vtkPiecewiseFunction()
for v, r, g, b, a in scene["entries"]:
    color.AddRGBPoint(v, r, g, b)
    opacity.AddPoint(v, a)
prop = vtk.vtkVolumeProperty()
prop.SetColor(color)
prop.SetScalarOpacity(opacity)
prop.SetScalarOpacityUnitDistance(1.0)
prop.SetInterpolationTypeToLinear()
prop.ShadeOff()
mapper = vtk.vtkUnstructuredGridVolumeRayCastMapper()
mapper.SetInputData(tets)
volume = vtk.vtkVolume()
volume.SetMapper(mapper)
volume.SetProperty(prop)

ren = vtk.vtkRenderer()
ren.SetBackground(*scene["background"])
ren.AddVolume(volume)
win = vtk.vtkRenderWindow()
win.SetOffScreenRendering(1)
win.AddRenderer(ren)
win.SetSize(scene["width"], scene["height"])
cam = ren.GetActiveCamera()
cam.SetPosition(*scene["eye"])
cam.SetFocalPoint(*scene["target"])
cam.SetViewUp(*scene["up"])
cam.SetViewAngle(scene["fov"])
ren.ResetCameraClippingRange()

t = time.perf_counter()
win.Render()
setup = time.perf_counter() - t
frames = []
for i in range(runs):
    cam.Azimuth(1e-3 if i % 2 == 0 else -1e-3)
    t = time.perf_counter()
    win.Render()
    frames.append(time.perf_counter() - t)
cam.SetPosition(*scene["eye"])
cam.SetFocalPoint(*scene["target"])
cam.SetViewUp(*scene["up"])
win.Render()
grab = vtk.vtkWindowToImageFilter()
grab.SetInput(win)
grab.ReadFrontBufferOff()
grab.Update()
png = vtk.vtkPNGWriter()
png.SetFileName(out)
png.SetInputConnection(grab.GetOutputPort())
png.Write()
print(json.dumps({"setup_s": setup, "frame_s": statistics.median(frames) if frames else setup, "frames": frames,
                  "tets": tets.GetNumberOfCells()}))
