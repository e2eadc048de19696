"""EVA analysis harnesses of the generated controller, written from the struct model.

One harness per robot: a ``main`` that calls one ``case_K`` function after the other, each
building a ``busr_state`` inside the state invariant and a ``busr_inputs`` of one input class,
running ``busr_step`` once and asserting (ACSL, checked by EVA) that the outputs are finite and
the state is inside the invariant again.  Each case has its own call site, so EVA analyses the
step once per class; together the classes cover every input: either every checked field holds
a value its check accepts (case 0: each such field over its whole accepted range), or some
field K fails its check (one case per field and side: NaN or beyond the upper limit, or beyond
the lower one; every other field any bit pattern).  Fields the step never reads (neighbour
slots past ``n_neighbours``) are any bit pattern in every case.  Fixed point needs no classes:
every int32 is a number, so one case has every input and state field any int32.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

from busr.control import controller as ctl
from busr.numeric.backends import Backend
from busr.numeric.constants import ADRC_STATE_LIMIT
from busr.numeric.structs import REAL, Field, describe, resolved_dims
from codegen.literals import c_literal

STATE_BOUND = {"f32": ADRC_STATE_LIMIT, "f64": ADRC_STATE_LIMIT}
"""|x| bound of every real state field in the float invariant (see docs/proof.md): the bound at
which the reference saturates the ADRC states."""

INPUT_CHECK: dict[str, str] = {
    "pos": "pos_limit",
    "yaw": "yaw_limit",
    "vel": "vel_limit",
    "leader_pos": "pos_limit",
    "leader_vel": "vel_limit",
    "neighbour_pos": "pos_limit",
    "neighbour_age": "age",
    "neighbour_valid": "flag",
}
"""What ``controller.inputs_valid`` accepts for each input field: ``|x| <= params.LIMIT``, a
finite age >= 0, a flag 0 or 1.  Soundness does not depend on this table (the classes cover
every input whatever it says); a wrong entry only costs precision, i.e. alarms."""


@dataclass(frozen=True)
class Scalar:
    """One scalar lvalue of a struct: its C path, the struct field and its slot (or None)."""

    path: str
    field: Field
    slot: int | None  # the neighbour slot index for BUSR_MAX_NEIGHBOURS arrays


def scalars(cls: type, max_neighbours: int, prefix: str = "") -> list[Scalar]:
    """Every scalar of struct-model class ``cls`` in declaration order (nested structs flattened)."""
    out: list[Scalar] = []
    for f in describe(cls).fields:
        if f.nested is not None:
            out += scalars(f.nested, max_neighbours, f"{prefix}{f.name}.")
            continue
        dims = resolved_dims(f, max_neighbours)
        slotted = bool(f.dims) and f.dims[0] == "BUSR_MAX_NEIGHBOURS"
        for idx in itertools.product(*(range(d) for d in dims)):
            path = prefix + f.name + "".join(f"[{i}]" for i in idx)
            out.append(Scalar(path, f, idx[0] if slotted else None))
    return out


def _above(b: Backend, v) -> str:  # noqa: ANN001 (a backend value)
    """The literal of the next value of b's type above the positive value v."""
    return c_literal(b, b.from_bits(b.bits(v) + 1))


def controller_harness(b: Backend, params, param_name: str, max_neighbours: int) -> str:  # noqa: ANN001
    """The harness C of one robot (``params``: its typed RobotParams, ``param_name``: the
    ``const busr_params`` the generated busr_config.c defines for it)."""
    fixed = b.kind == "fixed"
    inputs = scalars(ctl.RobotInputs, max_neighbours)
    state = scalars(ctl.RobotState, max_neighbours)
    outputs = scalars(ctl.RobotOutputs, max_neighbours)
    for s in inputs:
        if s.field.name not in INPUT_CHECK:
            raise ValueError(f"busr_inputs.{s.field.name}: no entry in codegen.harness.INPUT_CHECK")
    lines = [
        "/* EVA harness: one busr_step from any state inside the invariant, for every input. */",
        '#include "__fc_builtin.h"',
        "#include <float.h>",
        "#include <stdint.h>",
        '#include "busr_config.h"',
        '#include "busr_controller.h"',
        "",
    ]
    if fixed:
        lines += _fixed_body(param_name)
        return "\n".join(lines) + "\n"
    interval = "Frama_C_float_interval" if b.bits_width == 32 else "Frama_C_double_interval"
    bound = c_literal(b, b.const(STATE_BOUND[b.name]))
    maxv = "FLT_MAX" if b.bits_width == 32 else "DBL_MAX"
    lines += [
        f"#define STATE_BOUND {bound}",
        "",
        "static busr_real any_real(void)",
        "{",
        "    busr_real x;",
        "    Frama_C_make_unknown((char *)&x, sizeof x);",
        "    return x;",
        "}",
        "",
        "static int32_t any_int(void)",
        "{",
        "    return Frama_C_interval(INT32_MIN, INT32_MAX);",
        "}",
        "",
        "/* Any state inside the invariant: every real field finite within +-STATE_BOUND, every",
        "   integer field any int32. */",
        "static void invariant_state(busr_state *s)",
        "{",
    ]
    for s in state:
        rhs = f"{interval}(-STATE_BOUND, STATE_BOUND)" if s.field.ctype == REAL else "any_int()"
        lines.append(f"    s->{s.path} = {rhs};")
    lines += [
        "}",
        "",
        "/* The state is inside the invariant again, the outputs finite. */",
        "static void check(const busr_state *s, const busr_outputs *out)",
        "{",
    ]
    for s in state:
        if s.field.ctype == REAL:
            lines.append(
                f"    /*@ assert invariant: \\is_finite(s->{s.path}) && "
                f"-STATE_BOUND <= s->{s.path} <= STATE_BOUND; */"
            )
    for s in outputs:
        if s.field.ctype == REAL:
            lines.append(f"    /*@ assert finite_output: \\is_finite(out->{s.path}); */")
    lines += ["}", ""]
    checked = [s for s in inputs if s.slot is None or s.slot < params.n_neighbours]
    cases: list[tuple[str, dict[str, str]]] = [("every input accepted by the check", {})]
    for s in checked:
        kind = INPUT_CHECK[s.field.name]
        if kind == "flag":
            cases.append((f"{s.path} below 0", {s.path: "Frama_C_interval(INT32_MIN, -1)"}))
            cases.append((f"{s.path} above 1", {s.path: "Frama_C_interval(2, INT32_MAX)"}))
        elif kind == "age":  # each non-finite value apart: EVA joins +inf and -inf into [-inf, inf]
            tiny = "-0x1p-1074" if b.bits_width == 64 else "-0x1p-149f"
            cases.append((f"{s.path} NaN", {s.path: "(busr_real)NAN"}))
            cases.append((f"{s.path} +inf", {s.path: "(busr_real)INFINITY"}))
            cases.append((f"{s.path} below 0", {s.path: f"below({tiny})"}))
        else:
            lim = getattr(params, kind)
            up = _above(b, lim)
            cases.append((f"{s.path} NaN or above {kind}", {s.path: f"nan_or_above({up})"}))
            cases.append((f"{s.path} below -{kind}", {s.path: f"below(-{up})"}))
    lines += [
        "/* NaN or a value from lo up to +inf. */",
        "static busr_real nan_or_above(busr_real lo)",
        "{",
        "    switch (Frama_C_interval(0, 2)) {",
        "    case 0: return (busr_real)NAN;",
        "    case 1: return (busr_real)INFINITY;",
        f"    default: return {interval}(lo, {maxv});",
        "    }",
        "}",
        "",
        "/* A value from -inf up to hi. */",
        "static busr_real below(busr_real hi)",
        "{",
        f"    return Frama_C_interval(0, 1) ? -(busr_real)INFINITY : {interval}(-{maxv}, hi);",
        "}",
        "",
    ]
    for k, (what, override) in enumerate(cases):
        lines += [
            f"/* case {k}: {what} */",
            f"static void case_{k}(void)",
            "{",
            "    busr_state s;",
            "    busr_inputs in;",
            "    busr_outputs out;",
            "    invariant_state(&s);",
        ]
        for s in inputs:
            if s.path in override:
                rhs = override[s.path]
            elif k == 0 and s in checked:
                rhs = _accepted(b, s, params, interval, maxv)
            else:
                rhs = "any_real()" if s.field.ctype == REAL else "any_int()"
            lines.append(f"    in.{s.path} = {rhs};")
        lines += [f"    busr_step(&{param_name}, &s, &in, &out);", "    check(&s, &out);", "}", ""]
    lines += [
        "/* The classes with an input the check refuses (case_0, every input accepted, is an entry",
        "   of its own: it runs with EVA's default alarms on every non-finite float). */",
        "int main(void)",
        "{",
    ]
    lines += [f"    case_{k}();" for k in range(1, len(cases))]
    lines += ["    return 0;", "}"]
    return "\n".join(lines) + "\n"


def _accepted(b: Backend, s: Scalar, params, interval: str, maxv: str) -> str:  # noqa: ANN001
    """Every value the input check accepts for field ``s``."""
    kind = INPUT_CHECK[s.field.name]
    if kind == "flag":
        return "Frama_C_interval(0, 1)"
    if kind == "age":  # from -0: the check accepts both zeros, and EVA tells them apart
        return f"{interval}(-{c_literal(b, b.const(0.0))}, {maxv})"
    lim = c_literal(b, getattr(params, kind))
    return f"{interval}(-{lim}, {lim})"


def _fixed_body(param_name: str) -> list[str]:
    return [
        "/* Fixed point: every int32 is a number and every op saturates, so the invariant is the",
        "   type itself: every field of the state and of the inputs any int32. */",
        "int main(void)",
        "{",
        "    busr_state s;",
        "    busr_inputs in;",
        "    busr_outputs out;",
        "    Frama_C_make_unknown((char *)&s, sizeof s);",
        "    Frama_C_make_unknown((char *)&in, sizeof in);",
        f"    busr_step(&{param_name}, &s, &in, &out);",
        "    return 0;",
        "}",
    ]
