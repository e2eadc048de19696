"""How big a run is, checked before it starts: robot-steps, and the memory a recorded run needs.

A run of more than ``MAX_ROBOT_STEPS`` robot-steps (minutes to hours of Python) is refused
unless forced (``--force``); a forced run that records every step (``busr sim``, ``busr bus
stream``) must still fit in this machine's memory.
"""

from __future__ import annotations

import os

from busr.errors import ConfigError
from busr.scenario.schema import Config

MAX_ROBOT_STEPS = 10**7
# busr.sim.simulate records per robot-step: pos, ref, vel_desired, tau, achieved, force (3 float64
# each), thrust, servo (4 each), yaw (1) and the saturation and fault flags (int64)
RECORD_BYTES_PER_ROBOT_STEP = 8 * (6 * 3 + 2 * 4 + 1 + 2)


def physical_memory() -> int | None:
    """Bytes of RAM of this machine, when the OS says."""
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):
        return None


def check_run_size(
    cfg: Config, *, max_steps: int | None = None, force: bool = False, records: bool = False
) -> None:
    """ConfigError if the run is larger than the budget (unless ``force``) or, when it
    ``records`` every step, larger than memory."""
    steps = cfg.steps if max_steps is None else min(cfg.steps, max_steps)
    robot_steps = steps * cfg.n
    if robot_steps > MAX_ROBOT_STEPS and not force:
        raise ConfigError(
            f"simulation: {steps} steps x {cfg.n} robots = {robot_steps:.3g} robot-steps, more than "
            f"{MAX_ROBOT_STEPS:.0e}; lengthen simulation.step, shorten simulation.duration or pass --force"
        )
    ram = physical_memory()
    need = robot_steps * RECORD_BYTES_PER_ROBOT_STEP
    if records and ram is not None and need > ram // 2:
        raise ConfigError(
            f"simulation: recording {robot_steps:.3g} robot-steps needs {need / 2**30:.3g} GiB, more than "
            f"half of this machine's {ram / 2**30:.3g} GiB; lengthen simulation.step or shorten "
            "simulation.duration"
        )
