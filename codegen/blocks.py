"""The controller's C functions, traced from the reference and grouped by reference module.

``trace_controller`` runs ``busr.control.controller.initial_state`` and ``busr.control.controller.step``
through the tracer (``codegen.trace``); every block they reach becomes one C function, printed
by ``codegen.cprint`` into the C file of the Python module that defines it
(``busr/control/trig.py`` -> ``busr_trig.c`` / ``busr_trig.h``).
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass, field

from busr.control import controller
from busr.numeric.backends import Backend
from codegen.cprint import print_function, prototype, signature
from codegen.ir import Block, Call, For, Function, If, Op
from codegen.trace import Tracer

ENTRY_POINTS = (
    (controller.initial_state, []),
    (
        controller.step,
        [
            ("struct", controller.RobotParams),
            ("struct", controller.RobotState),
            ("struct", controller.RobotInputs),
        ],
    ),
)
"""The roots of the trace: the functions firmware and SIL call."""


@dataclass
class ModuleCode:
    """The C of one reference module: definitions, prototypes, what it includes."""

    module: str  # "trig", "allocation", ...
    summary: str
    functions: list[str] = field(default_factory=list)
    prototypes: list[str] = field(default_factory=list)
    cdef_prototypes: list[str] = field(default_factory=list)
    includes: set[str] = field(default_factory=set)

    @property
    def header(self) -> str:
        return f"busr_{self.module}.h"

    @property
    def source(self) -> str:
        return f"busr_{self.module}.c"

    @property
    def mirrors(self) -> str:
        return f"busr/control/{self.module}.py"


def trace_controller(b: Backend, max_neighbours: int) -> list[Function]:
    """Every C function of the controller, callees before callers."""
    tracer = Tracer(b, max_neighbours)
    for fn, specs in ENTRY_POINTS:
        tracer.trace(fn, specs)
    return tracer.order


def controller_modules(b: Backend, max_neighbours: int) -> list[ModuleCode]:
    """The traced functions printed and grouped into modules, in first-use order."""
    modules: dict[str, ModuleCode] = {}
    for fn in trace_controller(b, max_neighbours):
        if fn.module not in modules:
            doc = (importlib.import_module(f"busr.control.{fn.module}").__doc__ or fn.module).strip()
            summary = doc.splitlines()[0].rstrip(".")
            modules[fn.module] = ModuleCode(fn.module, summary)
        m = modules[fn.module]
        m.functions.append(print_function(fn))
        if not fn.static:
            m.prototypes.append(prototype(fn))
            m.cdef_prototypes.append(signature(fn, max_neighbours))
        m.includes |= {f"busr_{c.module}.h" for c in _callees(fn.body) if c.module != fn.module}
    return _dependency_order(list(modules.values()))


def _dependency_order(modules: list[ModuleCode]) -> list[ModuleCode]:
    """Modules after the ones they include (first-use order otherwise)."""
    out: list[ModuleCode] = []
    by_header = {m.header: m for m in modules}

    def visit(m: ModuleCode) -> None:
        if m in out:
            return
        for h in sorted(m.includes):
            if h in by_header:
                visit(by_header[h])
        out.append(m)

    for m in modules:
        visit(m)
    return out


def _callees(blk: Block) -> list[Function]:
    out: list[Function] = []
    for s in blk.stmts:
        if isinstance(s, Call):
            out.append(s.fn)
        elif isinstance(s, If):
            out += _callees(s.then) + _callees(s.other)
        elif isinstance(s, For):
            out += _callees(s.body)
        elif hasattr(s, "node") and isinstance(s.node, Op) and s.node.op == "call":
            out.append(s.node.args[0])
    return out
