"""Shared fixtures: the default model (loaded once), a seeded RNG, and a small motion library built once."""

from __future__ import annotations

import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import excavator_pin as ep


@pytest.fixture(scope="session")
def model() -> ep.ExcavatorModel:
    return ep.load_model()


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20261215)


@pytest.fixture
def model_copy(tmp_path: Path) -> Path:
    """A writable copy of the default model folder."""
    dst = tmp_path / "model"
    shutil.copytree(ep.default_model_path(), dst)
    return dst


def random_qa(model: ep.ExcavatorModel, rng: np.random.Generator, n: int) -> np.ndarray:
    """n random actuated coordinates over the whole stroke box and swing range."""
    lo, hi = model.qa_lower, model.qa_upper
    return lo + rng.random((n, model.na)) * (hi - lo)


#: the shared motion library: 3 x 2 tasks, min-time-direct (one worker)
LIBRARY_SPEC = """modes = ["min-time-direct"]
[grid]
dig_x = [7.0, 7.3, 7.6]
truck_swing = [1.3, 1.5708]
"""


def cli_command(*args: str) -> list[str]:
    """The command line running ``python -m excavator_pin ARGS`` with this interpreter."""
    return [sys.executable, "-m", "excavator_pin", *args]


@pytest.fixture(scope="session")
def library_built(tmp_path_factory) -> dict:
    """The library, built by the CLI, SIGKILLed after its first stored plan, and built again (once per session:
    test_library.py and test_librarypolish.py share it)."""
    from excavator_pin.librarybuild import INDEX

    d = tmp_path_factory.mktemp("library")
    spec = d / "spec.toml"
    spec.write_text(LIBRARY_SPEC)
    lib = d / "lib"
    cmd = cli_command("library", "build", str(spec), "--out", str(lib), "--workers", "1", "--no-fit")
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    t0 = time.monotonic()
    index = lib / INDEX
    while time.monotonic() - t0 < 120:
        if index.is_file() and index.read_text().count("\n") >= 1:
            break
        if proc.poll() is not None:
            break
        time.sleep(0.05)
    killed_mid_build = proc.poll() is None
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    lines_at_kill = index.read_text().count("\n") if index.is_file() else 0
    rerun = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    return {"dir": d, "lib": lib, "spec": spec, "killed": killed_mid_build, "at_kill": lines_at_kill, "rerun": rerun}


@pytest.fixture(scope="session")
def motion_library(library_built):
    """The :class:`~excavator_pin.library.MotionLibrary` of :func:`library_built`, loaded and fitted once."""
    from excavator_pin.library import MotionLibrary

    lib = MotionLibrary.load(library_built["lib"])
    lib.fit()
    return lib
