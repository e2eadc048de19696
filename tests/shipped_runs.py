"""Closed-loop runs of the shipped scenarios, simulated once per test process and shared by the
tests that check them (the paper's tables, the figures, the [comms] defaults): the same run
gives the same bits wherever it is asked for, so sharing it changes no verdict.  The arrays are
read-only: a test that wrote into a shared run would raise instead of changing another's."""

from __future__ import annotations

import dataclasses
from functools import cache

import numpy as np

from busr.numeric.backends import make_backend
from busr.scenario.files import load_scenario
from busr.sim.simulate import SimResult, simulate


def shipped_run(
    name: str, numeric: str = "f64", controller: str | None = None, actuators: str | None = None
) -> SimResult:
    """``simulate(load_scenario(name), make_backend(numeric), controller, actuators)``."""
    cfg = load_scenario(name)
    return _run(name, numeric, controller or cfg.controller, actuators or cfg.actuators)


@cache
def _run(name: str, numeric: str, controller: str, actuators: str) -> SimResult:
    r = simulate(load_scenario(name), make_backend(numeric), controller, actuators)
    for f in dataclasses.fields(r):
        value = getattr(r, f.name)
        if isinstance(value, np.ndarray):
            value.flags.writeable = False
    return r
