"""``pyvslam.run`` is the real function (help() shows its signature), and importing it is lazy."""

from __future__ import annotations

import inspect
import pydoc
import subprocess
import sys

import pyvslam
import pyvslam.api


def test_pyvslam_run_is_the_api_function_itself() -> None:
    assert pyvslam.run is pyvslam.api.run
    params = inspect.signature(pyvslam.run).parameters
    assert list(params)[:3] == ["seq", "data_root", "images"]
    assert params["seed"].default == 0 and params["filter"].default == "none"
    text = pydoc.render_doc(pyvslam.run, renderer=pydoc.plaintext)
    assert "max_frames: 'int | None' = None" in text
    assert "Run the monocular odometry over one sequence." in text
    assert "run" in dir(pyvslam)


def test_import_pyvslam_alone_loads_neither_opencv_nor_numpy() -> None:
    code = "import sys, pyvslam; print(sorted({'cv2', 'numpy'} & set(sys.modules)))"
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True)
    assert out.stdout.strip() == "[]"
