"""docs/tutorial.md runs as written and prints the numbers its text quotes.

The tutorial marks the commands to check as fenced ``bash tutorial-check`` blocks and what each
must print as the ``text tutorial-output`` block right after it. The blocks run in order in one
bash shell (``set -e``) from the repository root, with ``PYVSLAM_DATA`` pointing at the shared
clips. Their standard output is compared token by token with the quoted text: numbers within
2 % (relative) or 0.002 (absolute), whichever is larger, since a library version may move the
last digit; ``*`` stands for any token (a speed, which the machine decides); other words must be
equal. ``python tests/test_tutorial.py`` prints each block's output, to update the text.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
TUTORIAL = REPO / "docs" / "tutorial.md"
FENCE = re.compile(r"^```(\S*)(?: (\S+))?\n(.*?)^```$", re.M | re.S)
NUMBER = re.compile(r"^[-+]?\d[\d,]*\.?\d*(?:e[-+]?\d+)?$")
MARK = "=== tutorial-check block {} ==="
REL_TOL, ABS_TOL = 0.02, 0.002


def blocks(text: str) -> list[tuple[str, str | None]]:
    """(commands, expected output or None) for each ``tutorial-check`` block, in order."""
    out: list[tuple[str, str | None]] = []
    for match in FENCE.finditer(text):
        tag, body = match.group(2), match.group(3)
        if tag == "tutorial-check":
            out.append((body, None))
        elif tag == "tutorial-output":
            if not out or out[-1][1] is not None:
                raise ValueError("a tutorial-output block must follow a tutorial-check block")
            out[-1] = (out[-1][0], body)
    return out


def run_blocks(commands: list[str], env: dict[str, str]) -> list[str]:
    """Run the blocks in one shell; returns each block's standard output."""
    script = ["set -euo pipefail"]
    for k, body in enumerate(commands):
        script += [f"echo '{MARK.format(k)}'", body]
    done = subprocess.run(["bash", "-c", "\n".join(script)], cwd=REPO, env=env, text=True,
                          capture_output=True, check=False)
    if done.returncode != 0:
        raise AssertionError(f"the tutorial's commands failed:\n{done.stderr[-3000:]}")
    parts = re.split(r"^=== tutorial-check block \d+ ===\n", done.stdout, flags=re.M)
    return parts[1:]


def _number(token: str) -> float | None:
    token = token.strip("()[]{},;:%'\"")
    return float(token.replace(",", "")) if NUMBER.match(token) else None


def differences(expected: str, got: str) -> list[str]:
    """What differs between a quoted output and a printed one (empty: they agree)."""
    want, have = expected.split(), got.split()
    if len(want) != len(have):
        return [f"{len(want)} tokens quoted, {len(have)} printed:\n{got}"]
    out = []
    for w, h in zip(want, have, strict=True):
        if w == "*":
            continue
        a, b = _number(w), _number(h)
        if a is not None and b is not None:
            if abs(a - b) > max(REL_TOL * abs(a), ABS_TOL):
                out.append(f"{w} quoted, {h} printed")
        elif w != h:
            out.append(f"{w!r} quoted, {h!r} printed")
    return out


def _env() -> dict[str, str]:
    shared = os.environ.get("PYVSLAM_SHARED_DATA", str(REPO.parent / "shared" / "data"))
    return {**os.environ, "PYVSLAM_DATA": shared, "MPLBACKEND": "Agg",
            "PYTHONPATH": str(REPO)}


def test_tutorial_blocks_are_paired():
    found = blocks(TUTORIAL.read_text())
    assert len(found) >= 6
    assert sum(expected is not None for _, expected in found) >= 5


def test_differences_tolerates_the_stated_tolerance_only():
    assert differences("ATE 0.283 m, * frames/s", "ATE 0.287 m, 41.2 frames/s") == []
    assert differences("ATE 0.283 m", "ATE 0.300 m") == ["0.283 quoted, 0.300 printed"]
    assert differences("156/160 posed", "156/160 posed") == []
    assert differences("a b", "a") != []


@pytest.mark.slow
def test_tutorial_runs_and_prints_what_it_quotes():
    env = _env()
    if not (Path(env["PYVSLAM_DATA"]) / "KITTI" / "sequences" / "07").is_dir():
        pytest.skip(f"the shared clips are not in {env['PYVSLAM_DATA']} (PYVSLAM_SHARED_DATA)")
    found = blocks(TUTORIAL.read_text())
    outputs = run_blocks([cmd for cmd, _ in found], env)
    assert len(outputs) == len(found)
    problems = []
    for k, ((_, expected), got) in enumerate(zip(found, outputs, strict=True)):
        if expected is not None:
            problems += [f"block {k}: {d}" for d in differences(expected, got)]
    assert not problems, "\n".join(problems)


if __name__ == "__main__":  # print what each block prints now, to update the tutorial
    found = blocks(TUTORIAL.read_text())
    for k, got in enumerate(run_blocks([cmd for cmd, _ in found], _env())):
        print(f"--- block {k} ---\n{got}", end="")
    sys.exit(0)
