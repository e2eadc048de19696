"""What one SIL or PIL run reports (``RunResult``) and the names of the values it compares."""

from __future__ import annotations

from dataclasses import asdict, dataclass

from busr.errors import ConfigError
from sil import layout as structs
from sil.compare import Mismatch

CALL_MODES = ("batch", "single")
OUTPUT_FIELDS = tuple(f.name for f in structs.OUTPUTS.fields)
STATE_FIELDS = tuple(f.name for f in structs.STATE.fields)


@dataclass
class RunResult:
    """Counts of one SIL or PIL run (one scenario, numeric, controller, actuator mode)."""

    scenario: str
    numeric: str
    controller: str
    actuators: str
    call: str
    robots: int
    steps: int
    values_compared: int
    mismatches: int
    fault_steps: int
    saturated_steps: int
    seconds: float
    first_mismatch: Mismatch | None = None

    def to_dict(self) -> dict:
        d = asdict(self)
        d["first_mismatch"] = self.first_mismatch.to_dict() if self.first_mismatch else None
        return d


def check_call(call: str) -> None:
    if call not in CALL_MODES:
        raise ConfigError(f"call: expected one of {', '.join(CALL_MODES)}, got {call!r}")
