"""The intermediate form the tracer records and the C printer prints.

A traced block becomes a ``Function``: parameters, a body of ``Block`` statements, results.
Values are ``Expr`` nodes: a C lvalue (``Ref``: a variable and an access path), a literal, or an
op of ``busr_numeric.h`` applied to other nodes.  Every op node was recorded in evaluation
order as a ``Let`` in the block that was current; the printer names it, inlines it into its
one use, or drops it when nothing needs it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

REAL = "real"
INT = "int"
BOOL = "bool"
C_SCALAR = {REAL: "busr_real", INT: "int32_t", BOOL: "int"}


class CodegenError(Exception):
    """The reference did something the C printer cannot express (names the block)."""


@dataclass(eq=False)
class Var:
    """A C variable.  ``kind``: param, out (an output pointer), local, carry, loop."""

    name: str
    kind: str
    t: str = REAL  # REAL / INT / BOOL for scalars and arrays of them; else a struct C name
    dims: tuple[int | str, ...] = ()
    struct: Any = None  # busr.numeric.structs.Struct of a struct variable
    const: bool = False  # parameter read-only (struct pointers and arrays)
    alias: Var | None = None  # storage shared with another variable (results forwarded)
    alias_path: tuple[Any, ...] = ()  # where in ``alias`` (e.g. slot j of a slot array)
    declared: bool = False
    cname: str = ""  # unique C name, set by the printer

    def root(self) -> Var:
        v = self
        while v.alias is not None:
            v = v.alias
        return v

    @property
    def pointer(self) -> bool:
        """Accessed through a pointer: struct parameters and every output."""
        r = self.root()
        return r.kind == "out" or (r.kind == "param" and r.struct is not None)


class Expr:
    """A value: ``t`` is REAL, INT or BOOL."""

    t: str
    name: str | None = None  # the Python local it was first bound to


@dataclass(eq=False)
class Ref(Expr):
    """``var`` followed by ``path`` (field names and indices; an index may be a loop Ref)."""

    var: Var
    path: tuple[Any, ...]
    t: str = REAL
    name: str | None = None


@dataclass(eq=False)
class Lit(Expr):
    text: str
    t: str = REAL
    name: str | None = None


@dataclass(eq=False)
class Op(Expr):
    """``op`` applied to ``args`` (Exprs or Python ints).  ``call`` ops name a function."""

    op: str
    args: tuple[Any, ...]
    t: str = REAL
    name: str | None = None
    let: Let | None = None


@dataclass(eq=False)
class Let:
    node: Op


@dataclass(eq=False)
class Assign:
    target: Ref
    value: Expr


@dataclass(eq=False)
class Declare:
    var: Var
    init: Expr | None = None  # scalars only


@dataclass(eq=False)
class If:
    cond: Expr
    then: Block
    other: Block


@dataclass(eq=False)
class For:
    index: Var
    count: Expr
    body: Block


@dataclass(eq=False)
class Call:
    """A call whose results go to output variables (``outs``: the caller's vars)."""

    fn: Function
    args: tuple[Any, ...]  # Exprs, Vars (arrays / structs passed by address) or Refs to sub-arrays
    outs: tuple[Var, ...]


@dataclass(eq=False)
class Note:
    """A comment of the reference (the ``#`` lines above a statement), printed before the C of
    the statements that follow it in the block."""

    text: str


@dataclass(eq=False)
class Return:
    value: Expr


@dataclass(eq=False)
class Block:
    stmts: list[Any] = field(default_factory=list)
    parent: Block | None = None


@dataclass(eq=False)
class Function:
    name: str  # C name
    py_name: str
    module: str
    comment: str
    params: list[Var]
    outs: list[Var]  # output pointer parameters, after the inputs
    returns: str | None  # REAL / INT / BOOL when the result is one scalar
    body: Block
    static: bool = False
