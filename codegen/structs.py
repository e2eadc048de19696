"""The C structs of the generated controller, field for field the Python dataclasses.

``busr.controller`` (RobotParams, RobotState, RobotInputs, RobotOutputs) and
``busr.allocation`` (AllocationParams, Allocation) are mirrored in declaration order; the
only additions are the neighbour count ``n_neighbours`` (a Python tuple knows its length)
and fixed-size arrays of ``BUSR_MAX_NEIGHBOURS`` for the neighbour lists.  The header and
the cffi declarations are both rendered from these descriptions.
"""

from __future__ import annotations

from dataclasses import dataclass

REAL = "busr_real"
INT = "int32_t"
MAXN = "BUSR_MAX_NEIGHBOURS"


@dataclass(frozen=True)
class Field:
    ctype: str
    name: str
    dims: tuple[int | str, ...] = ()  # MAXN stands for BUSR_MAX_NEIGHBOURS
    comment: str = ""


@dataclass(frozen=True)
class Struct:
    name: str
    comment: str
    fields: tuple[Field, ...]


def _axes(name: str, comment: str) -> Field:
    return Field(REAL, name, (3,), comment)


ALLOC_PARAMS = Struct(
    "busr_alloc_params",
    "Typed allocation parameters of one robot (busr.allocation.AllocationParams).",
    (
        Field(INT, "limited", (), "1: per-thruster limits, desaturation, servo clamp"),
        Field(INT, "auto_base", (), "1: the smallest feasible common base f_x_base"),
        Field(REAL, "f_x_base", (), "fixed horizontal base (N), used when auto_base == 0"),
        Field(REAL, "f_max", (), "Table 1 thrust limit (N)"),
        Field(REAL, "chi_max", (), "servo limit (rad), eq. 16 constraint"),
        Field(REAL, "cot_chi_max", (), "cot(chi_max)"),
        Field(REAL, "f_x_min", (), "floor of every thruster's horizontal component (auto base)"),
    ),
)

ALLOCATION = Struct(
    "busr_allocation",
    "Result of the X-mode allocation (busr.allocation.Allocation).",
    (
        Field(REAL, "thrust", (4,), "F_1..F_4 (N)"),
        Field(REAL, "servo", (4,), "chi_1..chi_4 (rad)"),
        Field(REAL, "achieved", (3,), "B_X F: the force the thrusters produce"),
        Field(INT, "saturation", (), "bit i: F_i clipped; bit 4+i: chi_i clipped"),
    ),
)

PARAMS = Struct(
    "busr_params",
    "Typed parameters of one robot (busr.controller.RobotParams), filled at start-up.",
    (
        Field(INT, "controller", (), "BUSR_CONTROLLER_ADRC or BUSR_CONTROLLER_PID"),
        Field(REAL, "h", (), "control step (s)"),
        Field(REAL, "vertex", (2,), "eq. 21, own vertex in the VS frame"),
        Field(REAL, "cos_g0", (), "eq. 22, cos of the VS yaw gamma0"),
        Field(REAL, "sin_g0", (), "eq. 22, sin of the VS yaw gamma0"),
        Field(REAL, "alpha", (), "leader pinning weight alpha_i"),
        Field(INT, "n_neighbours", (), "neighbours heard (<= BUSR_MAX_NEIGHBOURS)"),
        Field(REAL, "neighbour_weight", (MAXN,), "a_ij of each neighbour heard"),
        Field(REAL, "neighbour_vertex", (MAXN, 2), "their vertices (eq. 21)"),
        _axes("k1", "eq. 23 outer-loop gains (surge, sway, heave)"),
        _axes("td_speed", "eq. 25 speed factor"),
        _axes("l1", "eq. 26, 2 omega"),
        _axes("l2", "eq. 26, omega^2"),
        _axes("b0", "eq. 26/28 input gain estimate b_u"),
        _axes("beta", "eq. 27 LSEF gain"),
        _axes("kp", "PID baseline gains"),
        _axes("ki", ""),
        _axes("kd", ""),
        Field(REAL, "v_max", (), "limited mode: |desired velocity| per axis"),
        Field(REAL, "pos_limit", (), "input validity limits"),
        Field(REAL, "vel_limit", ()),
        Field(REAL, "yaw_limit", ()),
        Field("busr_alloc_params", "alloc", ()),
    ),
)

STATE = Struct(
    "busr_state",
    "Controller memory carried from step to step (busr.controller.RobotState).",
    (
        _axes("td_x1", "eq. 25 tracked desired velocity, per axis"),
        _axes("leso_z1", "eq. 26 velocity estimate, predicted for the next step"),
        _axes("leso_z2", "eq. 26 total-disturbance estimate, predicted for the next step"),
        _axes("pid_integral", "PID baseline integrators"),
        Field(INT, "saturated", (), "the last allocation saturated (freezes the PID integrators)"),
    ),
)

INPUTS = Struct(
    "busr_inputs",
    "One step's measurements and messages in the backend type (busr.controller.RobotInputs).",
    (
        _axes("pos", "own inertial position x, y, z (m)"),
        Field(REAL, "yaw", (), "own yaw theta (rad), in [-pi, pi]"),
        _axes("vel", "own body (= RG) velocity u, v, w (m/s)"),
        _axes("leader_pos", "virtual leader position at t_k (inertial)"),
        _axes("leader_vel", "and velocity"),
        Field(REAL, "neighbour_pos", (MAXN, 3), "as received, inertial (params.n_neighbours used)"),
    ),
)

OUTPUTS = Struct(
    "busr_outputs",
    "Everything one step produces (busr.controller.RobotOutputs).",
    (
        _axes("vel_desired", "eq. 23 (RG frame)"),
        _axes("tau", "eq. 28 force demand (RG frame)"),
        Field(REAL, "thrust", (4,), "F_1..F_4 (N)"),
        Field(REAL, "servo", (4,), "chi_1..chi_4 (rad)"),
        _axes("achieved", "B_X F (what the LESO is fed in limited mode)"),
        Field(INT, "saturation", (), "allocation flags (bit i thrust i, bit 4+i servo i)"),
        Field(INT, "fault", (), "BUSR_FAULT_* flags; nonzero means the safe output was given"),
    ),
)
