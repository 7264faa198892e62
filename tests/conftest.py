"""Shared fixtures. Everything here builds real Drake systems; nothing is mocked."""

from __future__ import annotations

import os

import pytest

# Keep each test on one thread: the CI machine has 2 cores.
os.environ.setdefault("OMP_NUM_THREADS", "1")

from lfd_drake.resources import scenario_file  # noqa: E402


@pytest.fixture(scope="session")
def box1_scenario():
    from lfd_drake.sim.scenario import LoadScenario

    return LoadScenario(filename=scenario_file("box1"))


@pytest.fixture(scope="session")
def box1_runner(box1_scenario):
    """One built physics-only diagram (no camera) reused across tests."""
    from lfd_drake.demos.episode import EpisodeRunner

    return EpisodeRunner(box1_scenario, include_cameras=False)
