"""The one op-interception mechanism: a recording backend and the ``@block`` marker.

A controller block is a plain Python function of backend values, marked ``@block``.  On the
scalar backends the marker costs one attribute test.  Run through a ``Recorder`` instead,
every backend op, every structured choice and loop, and every block entry and exit goes to a
``Sink``.  The sinks are the consumers of the one recording:

- the C printer (``codegen.trace``) records on symbolic values and prints one C function per
  block;
- the fixed-point range analysis (``busr.analysis.ranges``) takes the peak magnitude per block;
- the op count (``benchmarks/target_cost.py``) counts ops per kind.

The concrete sinks evaluate choices and loops as the recorded backend does (a scalar backend,
or a batch backend of ``busr.numeric.batch``), so a recorded run gives the same bits as an unrecorded
one.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any, TypeVar

from busr.numeric.backends import Backend, Value
from busr.numeric.constants import constants

F = TypeVar("F", bound=Callable[..., Any])

ARITHMETIC = ("add", "sub", "mul", "div", "neg", "abs", "sqrt", "mul_int", "min", "max", "clamp")
"""Ops that return a backend value."""
CONVERSIONS = ("round_to_int",)
"""Ops that return a C int32."""
COMPARISONS = ("lt", "le", "gt", "ge", "eq", "is_finite_within")
"""Ops that return a truth value."""
LOGIC = ("land", "lor", "lnot", "iand", "ior", "iadd", "ieq", "itest", "select")
"""Truth-value and integer ops (free on every backend; printed as C operators)."""
OPS = (*ARITHMETIC, *CONVERSIONS, *COMPARISONS, *LOGIC)


def block(fn: F | None = None, *, writes: dict[str, int] | None = None) -> Any:
    """Mark a reference function as a block: one C function of the same name.

    The function's first argument is the backend; its docstring's first paragraph (the
    equation it implements) becomes the C comment.  ``writes={"s": 1}`` says that result 1
    replaces argument ``s`` (in C: ``s`` is updated in place instead of a separate output).
    """

    def mark(fn: F) -> F:
        @functools.wraps(fn)
        def wrapper(b: Backend, *args: Any) -> Any:
            rec = b.recording
            if rec is None:
                return fn(b, *args)
            return rec.sink.call(rec, fn, args)

        wrapper.__block__ = fn  # type: ignore[attr-defined]
        fn.__block_writes__ = dict(writes or {})  # type: ignore[attr-defined]
        return wrapper  # type: ignore[return-value]

    return mark(fn) if fn is not None else mark


def is_block(fn: Any) -> bool:
    return hasattr(fn, "__block__")


class Sink:
    """What a recording is told.  The defaults evaluate everything concretely."""

    def op(self, name: str, args: tuple[Any, ...], result: Any) -> None:
        """One backend op and its result."""

    def call(self, rec: Recorder, fn: Callable[..., Any], args: tuple[Any, ...]) -> Any:
        """A block call: by default run the block's body on the recorder."""
        return fn(rec, *args)

    def cond(self, rec: Recorder, pred: Any, then: Callable[[], Any], other: Callable[[], Any]) -> Any:
        """Choices and loops: as the recorded backend evaluates them."""
        return rec.inner.cond(pred, then, other)

    def fori(self, rec: Recorder, n: Any, body: Callable[[Any, Any], Any], init: Any) -> Any:
        return rec.inner.fori(n, body, init)

    def map_slots(self, rec: Recorder, n: Any, fn: Callable[[Any], Any]) -> Any:
        return rec.inner.map_slots(n, fn)

    def constants(self, rec: Recorder) -> Any:
        return constants(rec.inner)


def _recorded(name: str) -> Callable[..., Any]:
    def op(self: Recorder, *args: Any) -> Any:
        r = getattr(self.inner, name)(*args)
        self.sink.op(name, args, r)
        return r

    op.__name__ = name
    return op


class Recorder(Backend):
    """A backend that computes with ``inner`` and tells ``sink`` about every step."""

    def __init__(self, inner: Backend, sink: Sink) -> None:
        self.inner = inner
        self.sink = sink
        self.recording = self
        self.name = inner.name
        self.kind = inner.kind
        self.c_type = inner.c_type
        self.bits_width = inner.bits_width
        self.precision_bits = inner.precision_bits

    for _name in OPS:
        locals()[_name] = _recorded(_name)
    del _name

    def const(self, x: float) -> Value:
        return self.inner.const(x)

    def from_input(self, x: float) -> Value:
        return self.inner.from_input(x)

    def from_int(self, k: int) -> Value:
        return self.inner.from_int(k)

    def to_float(self, v: Value) -> float:
        return self.inner.to_float(v)

    def bits(self, v: Value) -> int:
        return self.inner.bits(v)

    def from_bits(self, raw: int) -> Value:
        return self.inner.from_bits(raw)

    def quiet(self) -> Any:
        return self.inner.quiet()

    def cond(self, pred: Any, then: Callable[[], Any], other: Callable[[], Any]) -> Any:
        return self.sink.cond(self, pred, then, other)

    def fori(self, n: Any, body: Callable[[Any, Any], Any], init: Any) -> Any:
        return self.sink.fori(self, n, body, init)

    def map_slots(self, n: Any, fn: Callable[[Any], Any]) -> Any:
        return self.sink.map_slots(self, n, fn)

    def __repr__(self) -> str:
        return f"<recorder of {self.inner.name} into {type(self.sink).__name__}>"


class BlockSink(Sink):
    """A concrete sink that knows which block each op runs in (``self.site``)."""

    def __init__(self) -> None:
        self.stack: list[str] = []

    @property
    def site(self) -> str:
        return self.stack[-1] if self.stack else ""

    def call(self, rec: Recorder, fn: Callable[..., Any], args: tuple[Any, ...]) -> Any:
        self.stack.append(fn.__name__)
        try:
            return fn(rec, *args)
        finally:
            self.stack.pop()
