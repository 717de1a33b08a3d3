"""The one thing pyproject.toml cannot say: ship the top-level data/ inside the packages.

The repository keeps the demo clip, the vocabulary and the YOLO model in ``data/`` beside the
packages; a wheel carries them as ``pyvslam/_data/demo``, ``pyvslam/_data/vocabulary`` and
``semantic_filter/_data/models`` (the mapping and the
file patterns are in pyproject.toml). Those two packages exist only through ``package-dir``, so
automatic discovery cannot find them: they are added to the discovered ones here.
"""

from setuptools import find_packages, setup

setup(
    packages=find_packages(include=["pyvslam*", "semantic_filter*"])
    + ["pyvslam._data.demo", "pyvslam._data.vocabulary", "semantic_filter._data.models"],
)
