"""Offline training and export (runs only in the train venv; skipped where ultralytics is absent).

The claim under test: a training run, its validation and the ONNX export make no network
connection at all (an audit hook records every socket connect and DNS lookup).
"""

from __future__ import annotations

import importlib.util
import sys

import cv2
import numpy as np
import pytest

pytestmark = pytest.mark.skipif(
    importlib.util.find_spec("ultralytics") is None or importlib.util.find_spec("torch") is None,
    reason="ultralytics/torch not installed (the optional `train` extra; CI never has it)",
)

ATTEMPTS: list[tuple[str, tuple]] = []
_WATCHING = [False]


def _hook(event: str, args: tuple) -> None:
    if _WATCHING[0] and event in ("socket.connect", "socket.getaddrinfo", "urllib.Request"):
        ATTEMPTS.append((event, args))


sys.addaudithook(_hook)  # audit hooks cannot be removed; _WATCHING turns this one on and off


def tiny_dataset(root, n_images=8, size=96, seed=0):
    """Bright squares on dark noise, two classes (square or bar), a YOLO folder with data.yaml."""
    from semantic_filter.yolo_dataset import write_data_yaml

    rng = np.random.default_rng(seed)
    for i in range(n_images):
        split = "val" if i % 4 == 0 else "train"
        (root / "images" / split).mkdir(parents=True, exist_ok=True)
        (root / "labels" / split).mkdir(parents=True, exist_ok=True)
        img = rng.integers(0, 40, (size, size), dtype=np.uint8)
        rows = []
        for c in (0, 1):
            w, h = (24, 24) if c == 0 else (36, 12)
            x, y = rng.integers(2, size - 38), rng.integers(2, size - 26)
            img[y : y + h, x : x + w] = 220
            rows.append(f"{c} {(x + w / 2) / size} {(y + h / 2) / size} {w / size} {h / size}\n")
        cv2.imwrite(str(root / "images" / split / f"f{i}.png"), img)
        (root / "labels" / split / f"f{i}.txt").write_text("".join(rows))
    write_data_yaml(root, {0: "class1", 1: "class2"}, {"l": 16, "th": 0.25, "grouping": "eq11"})
    return root


def test_train_validate_export_make_no_network_connection(tmp_path):
    from semantic_filter.yolo_train import export_onnx, offline_environment, train

    offline_environment(tmp_path / "run")  # before ultralytics is imported anywhere
    data = tiny_dataset(tmp_path / "data")
    _WATCHING[0] = True
    try:
        result = train(data, model="yolov8n.yaml", epochs=1, imgsz=64, batch=4,
                       out=tmp_path / "run")
        onnx_path = export_onnx(result["weights"], tmp_path / "m.onnx", imgsz=64)
    finally:
        _WATCHING[0] = False
    assert ATTEMPTS == []
    names = [m["name"] for m in result["metrics"]]
    assert names[0] == "all"
    assert all(0.0 <= m["map50"] <= 1.0 for m in result["metrics"])

    from semantic_filter.yolo_onnx import load_model

    _, info = load_model(onnx_path)
    assert info.names == {0: "class1", 1: "class2"}
    assert info.imgsz == 64
    assert info.meta["nc"] == "2" and info.meta["l"] == "16" and info.meta["grouping"] == "eq11"
    assert info.tiles == "none"  # trained on whole images: frames are not cut


def test_a_spent_budget_stops_training_and_resume_goes_on(tmp_path):
    import json

    import torch

    from semantic_filter.yolo_train import train

    data = tiny_dataset(tmp_path / "data")
    run = tmp_path / "run"
    # A budget of 0.036 s is spent at the first batch: that epoch ends there and is saved.
    first = train(data, epochs=3, imgsz=64, batch=4, out=run, budget_hours=1e-5)
    weights = run / "train" / "weights"
    ledger = json.loads((run / "budget.json").read_text())
    assert ledger["epoch"] == 1 and ledger["budget_s"] == pytest.approx(0.036)
    assert first["spent_s"] >= 0.036
    saved = torch.load(weights / "resume.pt", map_location="cpu", weights_only=False)
    assert saved["epoch"] == 0 and saved["optimizer"] is not None
    # Resumed without a limit it trains the two epochs left, from the saved optimizer state.
    train(data, epochs=3, imgsz=64, batch=4, out=run, resume=True)
    saved = torch.load(weights / "resume.pt", map_location="cpu", weights_only=False)
    assert saved["epoch"] == 2
    rows = (run / "train" / "results.csv").read_text().strip().splitlines()
    assert len(rows) == 1 + 3  # header and one row per epoch, none trained twice
    # A finished run resumed again is only validated.
    again = train(data, epochs=3, imgsz=64, batch=4, out=run, resume=True)
    assert (run / "train" / "results.csv").read_text().strip().splitlines() == rows
    assert again["metrics"][0]["name"] == "all"
