"""The tracer: runs the reference blocks on symbolic values and records them as ``codegen.ir``.

``Tracer`` is the C printer's sink of the one recording mechanism (``busr.numeric.record``).  The
reference runs unchanged on a ``Recorder`` whose inner backend (``Symbolic``) makes an IR node
for every op.  A ``@block`` call is recorded as a C call and its body traced once into its own
``Function``; ``cond`` becomes an ``if``/``else`` whose results meet in merge variables,
``fori`` a loop with carried variables, ``map_slots`` a loop filling a slot array.  Python
locals name the nodes they hold (read from the frames with ``sys.settrace``), so the C reads
like the Python.
"""

from __future__ import annotations

import dataclasses
import inspect
import linecache
import os
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

import busr.control
from busr.numeric.backends import Backend
from busr.numeric.constants import Constants, constants
from busr.numeric.record import ARITHMETIC, COMPARISONS, CONVERSIONS, Recorder, Sink
from busr.numeric.structs import MAXN, describe, is_cstruct
from codegen.ir import (
    BOOL,
    INT,
    REAL,
    Assign,
    Block,
    Call,
    CodegenError,
    Declare,
    Expr,
    For,
    Function,
    If,
    Let,
    Lit,
    Note,
    Op,
    Ref,
    Return,
    Var,
)

_REFERENCE_DIR = os.path.dirname(busr.control.__file__) + os.sep  # the blocks the C is made of
_CTYPES = {"real": REAL, "int": INT, "bool": BOOL}


class SlotArray:
    """A neighbour-slot array (first dimension BUSR_MAX_NEIGHBOURS), indexed by a loop index."""

    def __init__(self, var: Var, path: tuple[Any, ...], inner: tuple[int, ...], t: str) -> None:
        self.var, self.path, self.inner, self.t = var, path, inner, t

    def __getitem__(self, j: Any) -> Any:
        if isinstance(j, Expr):
            _check_int(j, "slot index")
        return _leaves_of(self.var, (*self.path, j), self.inner, self.t)

    def __len__(self) -> int:
        raise CodegenError("len() of a neighbour-slot array: pass the count (p.n_neighbours) instead")

    def __iter__(self) -> Iterator[Any]:
        raise CodegenError("iterating a neighbour-slot array: use b.fori / b.map_slots over p.n_neighbours")


def _check_int(e: Expr, what: str) -> None:
    if e.t not in (INT, BOOL):
        raise CodegenError(f"{what} must be an integer, got a {e.t} value")


def _leaves_of(var: Var, path: tuple[Any, ...], dims: tuple[int, ...], t: str) -> Any:
    """The Refs of an array (nested lists) or a scalar Ref."""
    if not dims:
        return Ref(var, path, t)
    return [_leaves_of(var, (*path, i), dims[1:], t) for i in range(dims[0])]


def _lit(x: Any) -> Expr:
    if isinstance(x, Expr):
        return x
    if isinstance(x, int) and getattr(x, "c_name", None):
        return Lit(x.c_name, INT)  # type: ignore[attr-defined]
    if isinstance(x, bool):
        return Lit("1" if x else "0", BOOL)
    if isinstance(x, int):
        return Lit(str(x), INT)
    raise CodegenError(f"a Python {type(x).__name__} ({x!r}) reached the C: use backend values")


class Symbolic(Backend):
    """A backend whose values are IR nodes: every op appends a ``Let`` to the current block."""

    kind_map = {
        **{n: REAL for n in ARITHMETIC},
        **{n: INT for n in CONVERSIONS},
        **{n: BOOL for n in COMPARISONS},
    }

    def __init__(self, tracer: Tracer, inner: Backend) -> None:
        self.tracer = tracer
        self.name = inner.name
        self.kind = inner.kind
        self.c_type = inner.c_type
        self.bits_width = inner.bits_width
        self.precision_bits = inner.precision_bits

    def _op(self, op: str, t: str, *args: Any) -> Op:
        node = Op(op, tuple(_lit(a) if isinstance(a, int | Expr) else a for a in args), t)
        let = Let(node)
        node.let = let
        self.tracer.block.stmts.append(let)
        return node

    def __getattribute__(self, name: str) -> Any:
        kinds = object.__getattribute__(self, "kind_map")
        if name in kinds:
            t = kinds[name]
            return lambda *args: self._op(name, t, *args)
        return object.__getattribute__(self, name)

    # truth values and integers, with constant folding so the C keeps no dead arms
    def land(self, p: Any, q: Any) -> Any:
        if isinstance(p, bool | int) and not isinstance(p, Expr):
            return q if p else False
        if isinstance(q, bool | int) and not isinstance(q, Expr):
            return p if q else False
        return self._op("land", BOOL, p, q)

    def lor(self, p: Any, q: Any) -> Any:
        if isinstance(p, bool | int) and not isinstance(p, Expr):
            return True if p else q
        if isinstance(q, bool | int) and not isinstance(q, Expr):
            return True if q else p
        return self._op("lor", BOOL, p, q)

    def lnot(self, p: Any) -> Any:
        return (not p) if not isinstance(p, Expr) else self._op("lnot", BOOL, p)

    def iand(self, a: Any, k: Any) -> Any:
        return a & k if not isinstance(a, Expr) and not isinstance(k, Expr) else self._op("iand", INT, a, k)

    def ior(self, a: Any, k: Any) -> Any:
        if not isinstance(a, Expr) and not isinstance(k, Expr):
            return a | k
        if not isinstance(a, Expr) and a == 0:
            return k
        if not isinstance(k, Expr) and k == 0:
            return a
        return self._op("ior", INT, a, k)

    def iadd(self, a: Any, k: Any) -> Any:
        return a + k if not isinstance(a, Expr) and not isinstance(k, Expr) else self._op("iadd", INT, a, k)

    def ieq(self, a: Any, k: Any) -> Any:
        return a == k if not isinstance(a, Expr) and not isinstance(k, Expr) else self._op("ieq", BOOL, a, k)

    def itest(self, a: Any, mask: int) -> Any:
        return (a & mask) != 0 if not isinstance(a, Expr) else self._op("itest", BOOL, a, mask)

    def select(self, p: Any, a: Any, b: Any) -> Any:
        if not isinstance(p, Expr):
            return a if p else b
        ta, tb = _lit(a).t, _lit(b).t
        if ta != tb and {ta, tb} != {INT, BOOL}:
            raise CodegenError(f"select between a {ta} and a {tb} value")
        return self._op("select", ta, p, a, b)

    def quiet(self) -> Any:
        return _nullcontext()


@contextmanager
def _nullcontext() -> Iterator[None]:
    yield


@dataclasses.dataclass
class _Frame:
    """The function being traced."""

    fn: Function
    top: Block


class Tracer(Sink):
    """Records the reference blocks reached from the roots as C functions (callees first)."""

    def __init__(self, backend: Backend, max_neighbours: int) -> None:
        self.inner = backend
        self.max_neighbours = max_neighbours
        self.functions: dict[tuple[Any, ...], Function] = {}
        self.order: list[Function] = []
        self.block = Block()
        self.frames: list[_Frame] = []
        self.struct_src: dict[int, tuple[Var, tuple[Any, ...]]] = {}
        self._keep: list[Any] = []  # keeps traced instances alive so ids stay unique
        self.rec = Recorder(Symbolic(self, backend), self)
        self._constants = _symbolic_constants(constants(backend))
        self._names_seen: dict[int, str] = {}
        self._sites: dict[tuple[Any, ...], list[Any]] = {}
        self._noted: set[tuple[Any, ...]] = set()
        self._site_rebinds: dict[tuple[Any, ...], bool] = {}

    # --- roots ----------------------------------------------------------------------
    def trace(self, fn: Callable[..., Any], specs: list[tuple[str, Any]]) -> Function:
        """Trace block ``fn`` as an entry point whose parameters are struct pointers
        (("struct", cls) each; those the block ``writes`` are updated in place)."""
        return self._function(fn.__block__, [("struct", cls) for _, cls in specs], root=True)  # type: ignore[attr-defined]

    # --- the sink interface -----------------------------------------------------------
    def constants(self, rec: Recorder) -> Constants:
        return self._constants

    def call(self, rec: Recorder, fn: Callable[..., Any], args: tuple[Any, ...]) -> Any:
        specs = [self._spec(a) for a in args]
        f = self._function(fn, specs)
        return self._emit_call(f, args, specs)

    def cond(self, rec: Recorder, pred: Any, then: Callable[[], Any], other: Callable[[], Any]) -> Any:
        if not isinstance(pred, Expr):
            return then() if pred else other()
        if pred.t != BOOL:
            _check_int(pred, "condition")  # an int parameter such as p->limited tests != 0
        outer = self.block
        then_block, else_block = Block(parent=outer), Block(parent=outer)
        self.block = then_block
        r1 = then()
        self.block = else_block
        r2 = other()
        self.block = outer
        shape = _shape(r1)
        if _shape(r2) != shape:
            raise CodegenError(f"the two sides of a cond return different shapes: {shape} and {_shape(r2)}")
        named = [f.__name__ for f in (then, other) if not f.__name__.startswith("<")]
        merged, targets = self._merge_vars(r1, outer, fallback=named[0] if named else "result")
        for blk, r in ((then_block, r1), (else_block, r2)):
            self._assign_groups(blk, targets, r)
        outer.stmts.append(If(pred, then_block, else_block))
        return merged

    def fori(self, rec: Recorder, n: Any, body: Callable[[Any, Any], Any], init: Any) -> Any:
        if not isinstance(n, Expr):
            for j in range(n):
                init = body(j, init)
            return init
        _check_int(n, "loop count")
        outer = self.block
        index = Var(_param_names(body)[0], "loop", INT)
        carried, targets = self._merge_vars(init, outer, kind="carry", fallback=_param_names(body)[-1])
        self._assign_groups(outer, targets, init, initial=True)
        blk = Block(parent=outer)
        self.block = blk
        new = body(Ref(index, (), INT), carried)
        self.block = outer
        if _shape(new) != _shape(init):
            raise CodegenError("a fori body must return its carry's shape")
        self._assign_groups(blk, targets, new, coalesce=False)
        outer.stmts.append(For(index, n, blk))
        return carried

    def map_slots(self, rec: Recorder, n: Any, fn: Callable[[Any], Any]) -> Any:
        if not isinstance(n, Expr):
            return [fn(j) for j in range(n)]
        _check_int(n, "slot count")
        outer = self.block
        index = Var(_param_names(fn)[0], "loop", INT)
        blk = Block(parent=outer)
        self.block = blk
        row = fn(Ref(index, (), INT))
        self.block = outer
        flat = row if isinstance(row, list | tuple) else None
        leaves = flat if flat is not None else [row]
        t = _lit(leaves[0]).t
        inner = (len(flat),) if flat is not None else ()
        var = Var("slots", "local", t, (MAXN, *inner))
        outer.stmts.append(Declare(var))
        whole = self._whole_var(row)
        slot = Ref(index, (), INT)
        if (
            whole is not None
            and whole.kind == "local"
            and whole.alias is None
            and self._declared_in(whole, blk)
        ):
            whole.alias, whole.alias_path = var, (slot,)
        else:
            for i, leaf in enumerate(leaves):
                blk.stmts.append(Assign(Ref(var, (slot, i) if flat is not None else (slot,), t), _lit(leaf)))
        outer.stmts.append(For(index, n, blk))
        return SlotArray(var, (), inner, t)

    # --- functions --------------------------------------------------------------------
    def _function(self, fn: Callable[..., Any], specs: list[tuple[Any, ...]], root: bool = False) -> Function:
        key = (fn, tuple(specs))
        if key in self.functions:
            return self.functions[key]
        for other_key in self.functions:
            if other_key[0] is fn:
                raise CodegenError(f"block {fn.__name__} is called with two different argument shapes")
        names = _params_of(fn)
        if len(names) != len(specs):
            raise CodegenError(f"block {fn.__name__}: {len(specs)} arguments for {len(names)} parameters")
        writes = getattr(fn, "__block_writes__", {})
        if writes and not root:
            raise CodegenError(f"block {fn.__name__} updates an argument in place: only an entry point may")
        params: list[Var] = []
        args: list[Any] = []
        for name, spec in zip(names, specs, strict=True):
            var, value = self._param(name, spec, inout=name in writes)
            params.append(var)
            args.append(value)
        func = Function(
            name=f"busr_{fn.__name__.lstrip('_')}",
            py_name=fn.__name__,
            module=fn.__module__.rsplit(".", 1)[-1],
            comment=_comment(fn),
            params=params,
            outs=[],
            returns=None,
            body=Block(),
            static=fn.__name__.startswith("_"),
        )
        outer_block = self.block
        self.block = func.body
        self.frames.append(_Frame(func, func.body))
        try:
            with self._naming():
                result = fn(self.rec, *args)
            self._results(func, result, {i: params[names.index(n)] for n, i in writes.items()})
        finally:
            self.frames.pop()
            self.block = outer_block
        self.functions[key] = func
        self.order.append(func)
        return func

    def _param(self, name: str, spec: tuple[Any, ...], inout: bool) -> tuple[Var, Any]:
        kind = spec[0]
        if kind == "scalar":
            var = Var(name, "param", spec[1])
            return var, Ref(var, (), spec[1])
        if kind == "array":
            _, t, dims, const = spec
            var = Var(name, "param", t, dims, const=const)
            return var, _leaves_of(var, (), dims, t)
        if kind == "slots":
            _, t, inner, const = spec
            var = Var(name, "param", t, (MAXN, *inner), const=const)
            return var, SlotArray(var, (), inner, t)
        if kind == "struct":
            cls = spec[1]
            var = Var(name, "param", describe(cls).name, struct=describe(cls), const=not inout)
            return var, self._instance(cls, var, ())
        raise CodegenError(f"parameter {name}: unsupported argument kind {kind}")

    def _instance(self, cls: type, var: Var, path: tuple[Any, ...]) -> Any:
        """A struct-model dataclass whose leaves are Refs into ``var`` at ``path``."""
        kwargs = {}
        for f in describe(cls).fields:
            p = (*path, f.name)
            t = REAL if f.ctype == "busr_real" else INT
            if f.nested is not None:
                kwargs[f.name] = self._instance(f.nested, var, p)
            elif f.dims and f.dims[0] == MAXN:
                kwargs[f.name] = SlotArray(var, p, tuple(int(d) for d in f.dims[1:]), t)
            elif f.dims:
                kwargs[f.name] = _leaves_of(var, p, tuple(int(d) for d in f.dims), t)
            else:
                kwargs[f.name] = Ref(var, p, t)
        obj = cls(**kwargs)
        self.struct_src[id(obj)] = (var, path)
        self._keep.append(obj)
        return obj

    def _results(self, func: Function, result: Any, inout: dict[int, Var]) -> None:
        groups = list(result) if isinstance(result, tuple) else [result]
        single = not isinstance(result, tuple)
        if single and not isinstance(result, list) and not is_cstruct(result) and not inout:
            value = _lit(result)
            func.returns = value.t
            func.body.stmts.append(Return(value))
            return
        used = {v.name for v in func.params}
        n_outs = len(groups) - len(inout)
        for i, g in enumerate(groups):
            if i in inout:
                target = inout[i]
            else:
                base = self._group_name(g) or ("out" if n_outs == 1 else f"out_{i}")
                name = base if base not in used else f"{base}_out"
                used.add(name)
                target = self._new_var(name, "out", g)
                func.outs.append(target)
            self._assign_group(func.body, target, g, coalesce=True)

    def _new_var(self, name: str, kind: str, g: Any) -> Var:
        if is_cstruct(g):
            s = describe(type(g))
            return Var(name, kind, s.name, struct=s)
        if isinstance(g, SlotArray):
            return Var(name, kind, g.t, (MAXN, *g.inner))
        if isinstance(g, list | tuple):
            dims, t = _array_shape(g)
            return Var(name, kind, t, dims)
        return Var(name, kind, _lit(g).t)

    # --- calls ------------------------------------------------------------------------
    def _spec(self, a: Any) -> tuple[Any, ...]:
        if isinstance(a, Expr):
            return ("scalar", a.t)
        if isinstance(a, bool):
            return ("scalar", BOOL)
        if isinstance(a, int):
            return ("scalar", INT)
        if isinstance(a, SlotArray):
            return ("slots", a.t, a.inner, a.var.const or a.var.kind == "param" and a.var.struct is not None)
        if is_cstruct(a):
            return ("struct", type(a))
        if isinstance(a, list | tuple):
            dims, t = _array_shape(a)
            return ("array", t, dims, len(dims) == 1 or self._const_source(a))
        raise CodegenError(f"cannot pass a {type(a).__name__} to a block")

    def _const_source(self, a: Any) -> bool:
        src = _array_source(a)
        return src is not None and src[0].root().const

    def _emit_call(self, f: Function, args: tuple[Any, ...], specs: list[tuple[Any, ...]]) -> Any:
        actual: list[Any] = []
        for a, spec, param in zip(args, specs, f.params, strict=True):
            actual.append(self._actual(a, spec, param.name))
        if f.returns is not None:
            return self.rec.inner._op("call", f.returns, f, *actual)  # type: ignore[attr-defined]
        outs = []
        results = []
        for o in f.outs:  # an unnamed result is named after the block: force_of_out
            name = o.name if not o.name.startswith("out") else f"{f.py_name.lstrip('_')}_{o.name}"
            v = Var(name, "local", o.t, o.dims, struct=o.struct)
            self.block.stmts.append(Declare(v))
            outs.append(v)
            results.append(self._view(v))
        self.block.stmts.append(Call(f, tuple(actual), tuple(outs)))
        return results[0] if len(results) == 1 else tuple(results)

    def _view(self, v: Var) -> Any:
        """The Python value a variable holds: Ref, nested lists, SlotArray or struct instance."""
        if v.struct is not None:
            return self._instance(v.struct.cls, v, ())
        if v.dims and v.dims[0] == MAXN:
            return SlotArray(v, (), tuple(int(d) for d in v.dims[1:]), v.t)
        return _leaves_of(v, (), tuple(int(d) for d in v.dims), v.t)

    def _actual(self, a: Any, spec: tuple[Any, ...], name: str = "arg") -> Any:
        kind = spec[0]
        if kind == "scalar":
            return _lit(a)
        if kind == "slots":
            return ("addr", a.var, a.path)
        if kind == "struct":
            src = self.struct_src.get(id(a))
            if src is None:
                var = self._new_var(name, "local", a)
                self.block.stmts.append(Declare(var))
                self._assign_group(self.block, var, a)
                src = (var, ())
            return ("addr", *src)
        src = _array_source(a)
        if src is None:
            dims, t = _array_shape(a)
            var = Var(_elements_name(a) or name, "local", t, dims)
            self.block.stmts.append(Declare(var))
            self._assign_group(self.block, var, a)
            src = (var, ())
        return ("addr", *src)

    # --- merges -----------------------------------------------------------------------
    def _merge_vars(
        self, r: Any, where: Block, kind: str = "local", fallback: str = "result"
    ) -> tuple[Any, list[Var]]:
        """Variables the results of a cond (or a loop's carry) meet in, named after the value,
        else after ``fallback`` (the branch function's or the carry parameter's name)."""
        targets: list[Var] = []

        def build(g: Any) -> Any:
            if isinstance(g, tuple) and not is_cstruct(g):
                return tuple(build(x) for x in g)
            var = self._new_var(self._group_name(g) or fallback, kind, g)
            where.stmts.append(Declare(var))
            targets.append(var)
            return self._view(var)

        return build(r), targets

    def _assign_groups(
        self, blk: Block, targets: list[Var], r: Any, initial: bool = False, coalesce: bool = True
    ) -> None:
        groups: list[Any] = []

        def flat(g: Any) -> None:
            if isinstance(g, tuple) and not is_cstruct(g):
                for x in g:
                    flat(x)
            else:
                groups.append(g)

        flat(r)
        for var, g in zip(targets, groups, strict=True):
            self._assign_group(blk, var, g, coalesce=coalesce and not initial)

    def _assign_group(self, blk: Block, target: Var, g: Any, coalesce: bool = False) -> None:
        whole = self._whole_var(g)
        if (
            coalesce
            and whole is not None
            and whole is not target
            and whole.kind == "local"
            and whole.alias is None
            and self._declared_in(whole, blk)
        ):
            whole.alias = target
            return
        for path, leaf in _leaf_paths(g):
            blk.stmts.append(Assign(Ref(target, path, _lit(leaf).t), _lit(leaf)))

    def _group_name(self, g: Any) -> str | None:
        """The Python name of a value: an op's local, or a named variable held whole."""
        if isinstance(g, Op):
            return g.name
        var = self._whole_var(g)
        return var.name if var is not None and getattr(var, "named", False) else None

    def _whole_var(self, g: Any) -> Var | None:
        """The variable ``g`` is, whole (a struct instance, array or scalar of one variable)."""
        if is_cstruct(g):
            src = self.struct_src.get(id(g))
            return src[0] if src is not None and src[1] == () else None
        if isinstance(g, SlotArray):
            return g.var if g.path == () else None
        if isinstance(g, list | tuple):
            src = _array_source(g)
            return src[0] if src is not None and src[1] == () else None
        if isinstance(g, Ref) and g.path == () and not g.var.dims and g.var.struct is None:
            return g.var
        return None

    def _declared_in(self, var: Var, blk: Block) -> bool:
        """``var`` is declared in ``blk`` or a block nested in it (so it lives only there)."""

        def walk(b: Block) -> bool:
            for s in b.stmts:
                if isinstance(s, Declare) and s.var is var:
                    return True
                if isinstance(s, If) and (walk(s.then) or walk(s.other)):
                    return True
                if isinstance(s, For) and walk(s.body):
                    return True
            return False

        return walk(blk)

    # --- naming -----------------------------------------------------------------------
    @contextmanager
    def _naming(self) -> Iterator[None]:
        previous = sys.gettrace()

        last_line: dict[int, int] = {}
        bound: dict[int, set[str]] = {}

        def local(frame: Any, event: str, arg: Any) -> Any:
            if event in ("line", "return"):
                # the bindings new at this event were made by the line executed before it
                site = (frame.f_code, last_line.get(id(frame), frame.f_lineno))
                before = bound.setdefault(id(frame), set())
                for name, value in frame.f_locals.items():
                    if not name.startswith("_") and name not in ("b", "k", "self"):
                        self._name(value, name, site, rebinds=name in before)
                before.update(frame.f_locals)
                last_line[id(frame)] = frame.f_lineno
                if event == "line":
                    self._note(frame.f_code, frame.f_lineno)
            return local

        def global_(frame: Any, event: str, arg: Any) -> Any:
            fname = frame.f_code.co_filename
            if frame.f_code.co_name.startswith("<"):  # comprehensions and lambdas bind no locals of note
                return None
            if fname.startswith(_REFERENCE_DIR):
                return local
            return None

        sys.settrace(global_)
        try:
            yield
        finally:
            sys.settrace(previous)

    def _name(self, value: Any, name: str, site: tuple[Any, ...] = (), rebinds: bool = False) -> None:
        """Name ``value`` after the Python local ``name``.  One naming rule: the k-th value a
        reference line binds to a name that was free before the line first ran (a loop's k-th
        pass: thruster k, axis k) is ``name_k``; element k of a list is ``name_k`` (1-based, as the
        paper's F_1..F_4); every other re-binding of a name (``acc = f(acc, ...)``, a second line
        binding it) takes ``name_next``, ``name_next_2``, ... in the printer."""
        if isinstance(value, Op):
            if value.name is None:
                value.name = name
                self._count_site(value, name, site, rebinds)
            return
        if isinstance(value, list) and value and all(isinstance(x, Op) for x in value):
            for i, x in enumerate(value):
                if x.name is None:
                    x.name = f"{name}_{i + 1}"
            return
        var = self._whole_var(value) if not isinstance(value, Expr | int | float) else None
        if isinstance(value, Ref) and value.path == ():
            var = value.var
        if var is not None and var.kind in ("local", "carry") and not getattr(var, "named", False):
            var.name = name
            var.named = True  # type: ignore[attr-defined]
            self._count_site(var, name, site, rebinds)

    def _note(self, code: Any, line: int) -> None:
        """Record the ``#`` comment lines right above reference line ``line`` (once per block)."""
        if not self.frames or (id(self.frames[-1].fn), code, line) in self._noted:
            return
        self._noted.add((id(self.frames[-1].fn), code, line))
        text: list[str] = []
        n = line - 1
        while n > 0 and linecache.getline(code.co_filename, n).strip().startswith("#"):
            text.insert(0, linecache.getline(code.co_filename, n).strip().lstrip("#").strip())
            n -= 1
        text = [t for t in text if not t.startswith(("fmt:", "noqa", "type:"))]
        if text:
            self.block.stmts.append(Note(" ".join(text)))

    def _count_site(self, obj: Any, name: str, site: tuple[Any, ...], rebinds: bool) -> None:
        """Number the values one line binds to a name free before it (1, 2, ... in the block)."""
        obj.base_name = name
        if not site or not self.frames:
            return
        key = (id(self.frames[-1].fn), *site, name)
        if self._site_rebinds.setdefault(key, rebinds):
            return  # the line re-binds a name bound before it first ran: name_next
        seen = self._sites.setdefault(key, [])
        seen.append(obj)
        if len(seen) > 1:
            for k, x in enumerate(seen, 1):
                x.name = f"{name}_{k}"


def _elements_name(a: Any) -> str | None:
    """``name`` when the list ``a`` holds exactly name_1, name_2, ... (a reference list)."""
    names = [getattr(x, "name", None) for x in a]
    if not names or names[0] is None or not names[0].endswith("_1"):
        return None
    base = names[0][:-2]
    return base if names == [f"{base}_{i}" for i in range(1, len(a) + 1)] else None


def _local_names(blk: Block) -> set[str]:
    """Python names of the values computed in ``blk`` (outputs take other names)."""
    out: set[str] = set()
    for s in blk.stmts:
        if isinstance(s, Let) and s.node.name is not None:
            out.add(s.node.name)
        elif isinstance(s, If):
            out |= _local_names(s.then) | _local_names(s.other)
        elif isinstance(s, For):
            out |= _local_names(s.body)
    return out


def _symbolic_constants(k: Constants) -> Constants:
    values = {}
    for name, v in k.items():
        macro = f"BUSR_K_{name.upper()}"
        if isinstance(v, tuple):
            values[name] = tuple(Lit(f"{macro}_{i}", REAL) for i in range(len(v)))
        else:
            values[name] = Lit(macro, REAL)
    return Constants(**values)


def _params_of(fn: Callable[..., Any]) -> list[str]:
    names = list(inspect.signature(fn).parameters)
    return names[1:]


def _param_names(fn: Callable[..., Any]) -> list[str]:
    return list(inspect.signature(fn).parameters) or ["j"]


def _comment(fn: Callable[..., Any]) -> str:
    """The block's whole docstring (the C comment above its function)."""
    return (inspect.getdoc(fn) or "").strip()


def _shape(r: Any) -> Any:
    if is_cstruct(r):
        return (type(r).__name__,)
    if isinstance(r, SlotArray):
        return ("slots", r.inner, r.t)
    if isinstance(r, tuple):
        return ("tuple", tuple(_shape(x) for x in r))
    if isinstance(r, list):
        return ("list", tuple(_shape(x) for x in r))
    t = _lit(r).t
    return "int" if t == BOOL else t  # a truth value may meet an integer


def _array_shape(a: Any) -> tuple[tuple[int, ...], str]:
    if isinstance(a, list | tuple) and a:
        dims, t = _array_shape(a[0])
        return (len(a), *dims), t
    if isinstance(a, list | tuple):
        raise CodegenError("an empty list cannot become a C array")
    return (), _lit(a).t


def _array_source(a: Any) -> tuple[Var, tuple[Any, ...]] | None:
    """(var, path) when the nested list ``a`` is exactly an array lvalue of one variable."""
    if not isinstance(a, list | tuple) or not a:
        return None
    first = a[0]
    if isinstance(first, list | tuple):
        subs = [_array_source(x) for x in a]
        if any(s is None for s in subs):
            return None
        var, p0 = subs[0]  # type: ignore[misc]
        if not p0 or p0[-1] != 0:
            return None
        base = p0[:-1]
        for i, s in enumerate(subs):
            if s[0] is not var or s[1] != (*base, i):  # type: ignore[index]
                return None
        return _full_length(var, base, len(a))
    if not isinstance(first, Ref) or not first.path:
        return None
    var, base = first.var, first.path[:-1]
    for i, x in enumerate(a):
        if not isinstance(x, Ref) or x.var is not var or x.path != (*base, i):
            return None
    return _full_length(var, base, len(a))


def _full_length(var: Var, base: tuple[Any, ...], n: int) -> tuple[Var, tuple[Any, ...]] | None:
    """(var, base) if the array at ``base`` has exactly ``n`` elements."""
    dims: tuple[Any, ...] = var.dims
    struct = var.struct
    for step in base:
        if isinstance(step, str):
            f = next(f for f in struct.fields if f.name == step)
            struct = describe(f.nested) if f.nested is not None else None
            dims = f.dims
        else:
            dims = dims[1:]
    if dims and dims[0] == n:
        return var, base
    return None


def _leaf_paths(g: Any, path: tuple[Any, ...] = ()) -> Iterator[tuple[tuple[Any, ...], Any]]:
    if is_cstruct(g):
        for f in dataclasses.fields(g):
            yield from _leaf_paths(getattr(g, f.name), (*path, f.name))
    elif isinstance(g, SlotArray):
        raise CodegenError("a slot array can only be passed whole")
    elif isinstance(g, list | tuple):
        for i, x in enumerate(g):
            yield from _leaf_paths(x, (*path, i))
    else:
        yield path, g
