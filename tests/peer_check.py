"""Shared by the peer-oracle scripts: pass/fail counting and running mvis."""
import subprocess
import sys


class Checks:
    def __init__(self, mvis_path):
        self.mvis_path = mvis_path
        self.passed = self.failed = 0

    def check(self, name, cond, detail=""):
        if cond:
            self.passed += 1
        else:
            self.failed += 1
            print(f"FAIL {name}: {detail}", file=sys.stderr)

    def run(self, *args, ok=True):
        """mvis -q ARGS; raises when it fails and ok is set."""
        r = subprocess.run([self.mvis_path, "-q", *args], capture_output=True, text=True)
        if ok and r.returncode != 0:
            raise RuntimeError(f"mvis {' '.join(args)} failed: {r.stderr}")
        return r

    def finish(self):
        print(f"{self.passed} passed, {self.failed} failed")
        sys.exit(1 if self.failed else 0)


def read_vtu(path):
    """The unstructured grid of a .vtu file, read by VTK's own reader."""
    import vtk  # (only the scripts that read VTU files need VTK)

    r = vtk.vtkXMLUnstructuredGridReader()
    r.SetFileName(path)
    r.Update()
    return r.GetOutput()
