"""The library stays pure: calib imports neither MuJoCo nor the testbed."""

from __future__ import annotations

import subprocess
import sys


def test_calib_imports_neither_mujoco_nor_testbed():
    code = (
        "import importlib, pkgutil, sys, calib\n"
        "for m in pkgutil.iter_modules(calib.__path__):\n"
        "    importlib.import_module('calib.' + m.name)\n"
        "roots = ('mujoco', 'testbed', 'rerun')\n"
        "bad = sorted(k for k in sys.modules if k.split('.')[0] in roots)\n"
        "print(','.join(bad))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "", f"calib pulled in: {out.stdout.strip()}"


def test_importing_testbed_does_not_load_mujoco():
    """`import testbed` registers the gymnasium environment without loading MuJoCo."""
    code = "import sys, testbed; print('mujoco' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "False"
