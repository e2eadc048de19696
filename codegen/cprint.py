"""The C printer: one traced ``codegen.ir.Function`` -> readable C99.

Per function: liveness (what the results need; everything else is dropped, so no unused
variable reaches ``-Werror``), then use counts (an unnamed op used once is inlined into its
use when nothing in between writes what it reads), then names (Python locals first, ``tN``
for the rest), then the text.  Every op is printed as the ``busr_numeric.h`` call it is.
"""

from __future__ import annotations

import textwrap
from collections.abc import Iterator
from typing import Any

from busr.numeric.structs import MAXN, describe
from codegen.ir import (
    BOOL,
    C_SCALAR,
    INT,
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

C_KEYWORDS = frozenset(
    [
        "auto",
        "break",
        "case",
        "char",
        "const",
        "continue",
        "default",
        "do",
        "double",
        "else",
        "enum",
        "extern",
        "float",
        "for",
        "goto",
        "if",
        "inline",
        "int",
        "long",
        "register",
        "restrict",
        "return",
        "short",
        "signed",
        "sizeof",
        "static",
        "struct",
        "switch",
        "typedef",
        "union",
        "unsigned",
        "void",
        "volatile",
        "while",
        "bool",
        "true",
        "false",
    ]
)
INDENT = "    "
MAX_NESTING = 8
"""Calls nested deeper than this inside one statement get a name of their own (readability)."""

# Truth values are ints 0 / 1 and printed expressions have no side effects, so the reference's
# land / lor print as & / |: the validity and finiteness checks evaluate every term, branch-free
# and in constant time; the decisions they feed are the C's ``if``s and ``?:``s.
_OPERATORS = {"land": "&", "lor": "|", "iand": "&", "ior": "|", "iadd": "+", "ieq": "=="}


def dims_text(dims: tuple[Any, ...], max_neighbours: int | None = None) -> str:
    """``[3]``, ``[BUSR_MAX_NEIGHBOURS][2]`` (or the number, for cffi declarations)."""
    slots = "BUSR_MAX_NEIGHBOURS" if max_neighbours is None else str(max_neighbours)
    return "".join(f"[{slots if d == MAXN else d}]" for d in dims)


def _root(var: Var, path: tuple[Any, ...] = ()) -> tuple[Var, tuple[Any, ...]]:
    while var.alias is not None:
        path = (*var.alias_path, *path)
        var = var.alias
    return var, path


def _shape_at(var: Var, path: tuple[Any, ...]) -> str:
    """'struct', 'array' or 'scalar': what ``path`` names inside ``var``."""
    struct = var.struct
    dims: tuple[Any, ...] = var.dims
    for step in path:
        if isinstance(step, str):
            f = next(f for f in struct.fields if f.name == step)  # type: ignore[union-attr]
            struct = describe(f.nested) if f.nested is not None else None
            dims = f.dims
        else:
            dims = dims[1:]
    if dims:
        return "array"
    return "struct" if struct is not None else "scalar"


def signature(fn: Function, max_neighbours: int | None = None) -> str:
    """The C declarator of ``fn`` (``max_neighbours``: numeric slot dimensions, for cffi)."""
    parts = []
    for v in fn.params:
        if v.struct is not None:
            parts.append(f"{'const ' if v.const else ''}{v.struct.name} *{v.cname}")
        elif v.dims:
            parts.append(
                f"{'const ' if v.const else ''}{C_SCALAR[v.t]} {v.cname}{dims_text(v.dims, max_neighbours)}"
            )
        else:
            parts.append(f"{C_SCALAR[v.t]} {v.cname}")
    for v in fn.outs:
        if v.struct is not None:
            parts.append(f"{v.struct.name} *{v.cname}")
        elif v.dims:
            parts.append(f"{C_SCALAR[v.t]} {v.cname}{dims_text(v.dims, max_neighbours)}")
        else:
            parts.append(f"{C_SCALAR[v.t]} *{v.cname}")
    ret = C_SCALAR[fn.returns] if fn.returns is not None else "void"
    static = "static " if fn.static else ""
    return f"{static}{ret} {fn.name}({', '.join(parts) or 'void'})"


def comment(text: str, indent: str = "") -> str:
    """A C comment holding all of ``text``: its paragraphs re-wrapped, a paragraph with an indented
    line (an equation laid out by hand) kept line for line."""
    text = text.replace("*/", "* /")
    lines: list[str] = []
    for para in (p for p in text.strip().split("\n\n") if p.strip()):
        rows = para.strip("\n").split("\n")
        if lines:
            lines.append("")
        if any(r[:1].isspace() for r in rows[1:]):
            lines += [r.rstrip() for r in rows]
        else:
            lines += textwrap.wrap(" ".join(para.split()), 100 - len(indent))
    if len(lines) == 1:
        return f"{indent}/* {lines[0]} */"
    return "\n".join([f"{indent}/*", *(f"{indent} * {ln}".rstrip() for ln in lines), f"{indent} */"])


def prototype(fn: Function) -> str:
    return f"{comment(fn.comment)}\n{_wrap(signature(fn) + ';', '')}"


class _FunctionPrinter:
    def __init__(self, fn: Function) -> None:
        self.fn = fn
        self.live_vars: set[int] = set()
        self.live_nodes: set[int] = set()
        self.inline: set[int] = set()
        self.names: dict[int, str] = {}
        self.used_names: set[str] = set()
        self.field_names: dict[int, str] = {}  # an unnamed value -> the field it is assigned to
        self.loop_names: set[str] = set()  # loop indices: a later loop may take the same name
        self.open_loops: set[str] = set()
        self._temp = 0

    # --- analysis ---------------------------------------------------------------------
    def _always_live(self, var: Var) -> bool:
        r = var.root()
        return r.kind == "out" or (r.kind == "param")

    def _stmt_live(self, s: Any) -> bool:
        if isinstance(s, Let):
            return id(s.node) in self.live_nodes
        if isinstance(s, Assign):
            r = s.target.var.root()
            return self._always_live(r) or id(r) in self.live_vars
        if isinstance(s, Declare):
            return s.var.alias is None and id(s.var) in self.live_vars
        if isinstance(s, Call):
            return any(self._always_live(o) or id(o.root()) in self.live_vars for o in s.outs)
        if isinstance(s, Return):
            return True
        if isinstance(s, If):
            return any(self._stmt_live(x) for x in (*s.then.stmts, *s.other.stmts))
        if isinstance(s, For):
            return any(self._stmt_live(x) for x in s.body.stmts)
        if isinstance(s, Note):
            return False  # printed only before live code (see ``block``)
        raise TypeError(s)

    def _mark(self, e: Any) -> None:
        if isinstance(e, Ref):
            self.live_vars.add(id(e.var.root()))
            for step in _root(e.var, e.path)[1]:
                if isinstance(step, Expr):
                    self._mark(step)
        elif isinstance(e, Op):
            if id(e) not in self.live_nodes:
                self.live_nodes.add(id(e))
                for a in e.args:
                    self._mark(a)
        elif isinstance(e, tuple) and e and e[0] == "addr":
            self._mark(Ref(e[1], e[2]))

    def _mark_block(self, blk: Block) -> None:
        for s in blk.stmts:
            if not self._stmt_live(s):
                continue
            if isinstance(s, Let):
                for a in s.node.args:
                    self._mark(a)
            elif isinstance(s, Assign):
                self._mark(s.value)
                for step in _root(s.target.var, s.target.path)[1]:
                    if isinstance(step, Expr):
                        self._mark(step)
            elif isinstance(s, Call):
                for a in s.args:
                    self._mark(a)
            elif isinstance(s, Return):
                self._mark(s.value)
            elif isinstance(s, If):
                self._mark(s.cond)
                self._mark_block(s.then)
                self._mark_block(s.other)
            elif isinstance(s, For):
                self._mark(s.count)
                self._mark_block(s.body)

    def analyse(self) -> None:
        while True:
            before = (len(self.live_vars), len(self.live_nodes))
            self._mark_block(self.fn.body)
            if (len(self.live_vars), len(self.live_nodes)) == before:
                break
        self._decide_inlining()

    def _walk(self, blk: Block) -> Iterator[tuple[Block, int, Any]]:
        for i, s in enumerate(blk.stmts):
            yield blk, i, s
            if isinstance(s, If):
                yield from self._walk(s.then)
                yield from self._walk(s.other)
            elif isinstance(s, For):
                yield from self._walk(s.body)

    def _roots(self, s: Any) -> list[Any]:
        if isinstance(s, Assign):
            return [s.value, *(x for x in s.target.path if isinstance(x, Expr))]
        if isinstance(s, Call):
            return list(s.args)
        if isinstance(s, Return):
            return [s.value]
        if isinstance(s, If):
            return [s.cond]
        if isinstance(s, For):
            return [s.count]
        return []

    def _decide_inlining(self) -> None:
        pos: dict[int, tuple[Block, int]] = {}
        users: dict[int, list[Any]] = {}
        order: list[Op] = []
        seen: set[int] = set()

        def visit(e: Any, consumer: Any) -> None:
            if isinstance(e, Op):
                users.setdefault(id(e), []).append(consumer)
                if id(e) not in seen:
                    seen.add(id(e))
                    for a in e.args:
                        visit(a, ("node", e))
            elif isinstance(e, Ref):
                for step in e.path:
                    if isinstance(step, Expr):
                        visit(step, consumer)

        for blk, i, s in self._walk(self.fn.body):
            if isinstance(s, Let) and id(s.node) in self.live_nodes:
                pos[id(s.node)] = (blk, i)
                order.append(s.node)
            elif not isinstance(s, Let) and self._stmt_live(s):
                for r in self._roots(s):
                    visit(r, ("stmt", blk, i))
        final: dict[int, tuple[Block, int]] = {}
        depth: dict[int, int] = {}  # nesting of an inlined value inside the statement it joins
        for node in reversed(order):
            us = users.get(id(node), [])
            where = pos[id(node)]
            final[id(node)] = where
            depth[id(node)] = 0
            if len(us) != 1:
                continue
            u = us[0]
            if node.name is not None and not self._same_name_use(node, u):
                continue
            if node.name is not None and u[0] == "node":
                continue  # a rebinding chain (acc = f(acc, ...)): one statement per step
            level = 1 if u[0] == "stmt" else depth[id(u[1])] + 1
            if level > MAX_NESTING:
                continue
            target = (u[1], u[2]) if u[0] == "stmt" else final[id(u[1])]
            if target[0] is not where[0] or self._hazard(node, where[0], where[1], target[1]):
                continue
            self.inline.add(id(node))
            final[id(node)] = target
            depth[id(node)] = level

    @staticmethod
    def _same_name_use(node: Op, user: Any) -> bool:
        """A named value that is only handed to an output or rebinding of the same name."""
        base = _base_name(node)
        if user[0] == "node":
            return _base_name(user[1]) == base
        stmt = user[1].stmts[user[2]]
        if not isinstance(stmt, Assign) or stmt.target.path:
            return False
        return _base_name(stmt.target.var.root()) == base

    def _hazard(self, node: Op, blk: Block, start: int, end: int) -> bool:
        reads = {id(a.var.root()) for a in node.args if isinstance(a, Ref)}
        reads |= {id(a[1].root()) for a in node.args if isinstance(a, tuple) and a and a[0] == "addr"}
        if not reads:
            return False
        return any(reads & _writes(s) for s in blk.stmts[start + 1 : end])

    # --- names ------------------------------------------------------------------------
    def _unique(self, base: str) -> str:
        base = base if base.isidentifier() else "t"
        if base in C_KEYWORDS or base.startswith("busr_"):
            base = f"{base}_"
        name, k = base, 1
        while name in self.used_names:  # a name re-bound: name_next, name_next_2, ...
            name, k = (f"{base}_next" if k == 1 else f"{base}_next_{k}"), k + 1
        self.used_names.add(name)
        return name

    def _name_var(self, v: Var) -> None:
        if not v.cname:
            v.cname = self._unique(v.name)

    def node_name(self, node: Op) -> str:
        if id(node) not in self.names:
            if node.name is not None:
                self.names[id(node)] = self._unique(node.name)
            elif id(node) in self.field_names:  # unnamed in the reference: the field it goes to
                self.names[id(node)] = self._unique(self.field_names[id(node)])
            else:
                self._temp += 1
                while f"t{self._temp}" in self.used_names:
                    self._temp += 1
                self.names[id(node)] = self._unique(f"t{self._temp}")
        return self.names[id(node)]

    # --- expressions --------------------------------------------------------------------
    def lvalue(self, ref: Ref) -> str:
        var, path = _root(ref.var, ref.path)
        self._name_var(var)
        if var.kind == "out" and not var.dims and var.struct is None:
            return f"*{var.cname}"
        text = var.cname
        arrow = var.pointer and var.struct is not None
        for step in path:
            if isinstance(step, str):
                text += ("->" if arrow else ".") + step
                arrow = False
            elif isinstance(step, Expr):
                text += f"[{self.expr(step, top=True)}]"
            else:
                text += f"[{step}]"
        return text

    def addr(self, var: Var, path: tuple[Any, ...]) -> str:
        rvar, rpath = _root(var, path)
        self._name_var(rvar)
        shape = _shape_at(rvar, rpath)
        if shape == "array":
            return self.lvalue(Ref(var, path))
        if shape == "struct" and not rpath and rvar.pointer:
            return rvar.cname
        if shape == "scalar" and not rpath and rvar.kind == "out":
            return rvar.cname
        return "&" + self.lvalue(Ref(var, path))

    def expr(self, e: Any, top: bool = False) -> str:
        if isinstance(e, Ref):
            return self.lvalue(e)
        if isinstance(e, Lit):
            return e.text
        if isinstance(e, tuple) and e and e[0] == "addr":
            return self.addr(e[1], e[2])
        if not isinstance(e, Op):
            raise CodegenError(f"cannot print {e!r}")
        if id(e) not in self.inline:
            return self.node_name(e)
        return self.render(e, top)

    def render(self, e: Op, top: bool) -> str:
        if e.op == "call":
            fn = e.args[0]
            return f"{fn.name}({', '.join(self.expr(a, top=True) for a in e.args[1:])})"
        if e.op in ("land", "lor"):
            first = e.args[0]
            left = (
                self.render(first, top=True)
                if isinstance(first, Op) and first.op == e.op and id(first) in self.inline
                else self.expr(first)
            )
            text = f"{left} {_OPERATORS[e.op]} {self.expr(e.args[1])}"
        elif e.op in _OPERATORS:
            text = f"{self.expr(e.args[0])} {_OPERATORS[e.op]} {self.expr(e.args[1])}"
        elif e.op == "lnot":
            return f"!{self.expr(e.args[0])}"
        elif e.op == "itest":
            text = f"((uint32_t){self.expr(e.args[0])} & {e.args[1].text}u) != 0u"
        elif e.op == "select":
            c, a, b = (self.expr(x) for x in e.args)
            text = f"{c} ? {a} : {b}"
        else:
            op = "within" if e.op == "is_finite_within" else e.op
            return f"busr_{op}({', '.join(self.expr(a, top=True) for a in e.args)})"
        return text if top else f"({text})"

    # --- statements ---------------------------------------------------------------------
    def block(self, blk: Block, depth: int) -> list[str]:
        pad = INDENT * depth
        out: list[str] = []
        written: set[str] = set()
        live = [s for s in blk.stmts if self._stmt_live(s) or isinstance(s, Note)]
        while live and isinstance(live[-1], Note):  # a comment on code that printed nothing
            live.pop()
        live = [s for k, s in enumerate(live) if not (isinstance(s, Note) and isinstance(live[k + 1], Note))]
        merged: set[int] = set()
        for k, s in enumerate(live):
            if id(s) in merged:
                continue
            if isinstance(s, Note):
                out.append(comment(s.text, pad))
                continue
            if not isinstance(s, Assign):
                written = set()  # a result's assignments are consecutive: the hazard is within one run
            if (
                isinstance(s, Declare)
                and s.var.struct is None
                and not s.var.dims
                and k + 1 < len(live)
                and isinstance(live[k + 1], Assign)
                and live[k + 1].target.var is s.var
                and not live[k + 1].target.path
            ):
                self._name_var(s.var)
                init = self.expr(live[k + 1].value, top=True)
                out.append(_wrap(f"{pad}{C_SCALAR[s.var.t]} {s.var.cname} = {init};", pad))
                merged.add(id(live[k + 1]))
                continue
            if isinstance(s, Let):
                if id(s.node) in self.inline:
                    continue
                t = C_SCALAR[s.node.t]
                name = self.node_name(s.node)
                out.append(_wrap(f"{pad}const {t} {name} = {self.render(s.node, top=True)};", pad))
            elif isinstance(s, Declare):
                v = s.var
                self._name_var(v)
                if v.struct is not None:
                    out.append(f"{pad}{v.struct.name} {v.cname};")
                else:
                    out.append(f"{pad}{C_SCALAR[v.t]} {v.cname}{dims_text(v.dims)};")
            elif isinstance(s, Assign):
                target = self.lvalue(s.target)
                value = self.expr(s.value, top=True)
                if target == value:
                    continue
                reads = self._reads_text(s.value)
                if reads & written:
                    raise CodegenError(
                        f"{self.fn.py_name}: {target} is assigned from {sorted(reads & written)[0]}, "
                        "which an earlier assignment of the same result already overwrote"
                    )
                written.add(target)
                out.append(_wrap(f"{pad}{target} = {value};", pad))
            elif isinstance(s, Call):
                args = [self.expr(a, top=True) for a in s.args]
                args += [self.addr(o, ()) for o in s.outs]
                out.append(_wrap(f"{pad}{s.fn.name}({', '.join(args)});", pad))
            elif isinstance(s, Return):
                out.append(f"{pad}return {self.expr(s.value, top=True)};")
            elif isinstance(s, If):
                then = self.block(s.then, depth + 1)
                other = self.block(s.other, depth + 1)
                cond = self.expr(s.cond, top=True)
                if not then:
                    out.append(f"{pad}if (!({cond})) {{")
                    out += other
                else:
                    out.append(f"{pad}if ({cond}) {{")
                    out += then
                    if other:
                        out.append(f"{pad}}} else {{")
                        out += other
                out.append(f"{pad}}}")
            elif isinstance(s, For):
                if not s.index.cname:  # sequential loops share their index name (scoped to the loop)
                    free = s.index.name not in self.used_names or s.index.name in self.loop_names
                    s.index.cname = s.index.name if free and s.index.name not in self.open_loops else ""
                    self._name_var(s.index)
                    self.loop_names.add(s.index.cname)
                self.open_loops.add(s.index.cname)
                j = s.index.cname
                out.append(f"{pad}for (int32_t {j} = 0; {j} < {self.expr(s.count, top=True)}; ++{j}) {{")
                out += self.block(s.body, depth + 1)
                self.open_loops.discard(s.index.cname)
                out.append(f"{pad}}}")
        return out

    def _name_in_order(self, blk: Block) -> None:
        """Name the values in the order the reference computes them, so a later binding of a
        name is the one that takes ``name_next``: the variables a cond's results meet in
        (declared before its ``if``) are named after the values of its branches."""
        pending: list[Var] = []
        for s in blk.stmts:
            if not self._stmt_live(s):
                continue
            if isinstance(s, Declare):
                pending.append(s.var)
                continue
            if not isinstance(s, If):
                for v in pending:
                    self._name_var(v)
                pending = []
            if isinstance(s, Let) and id(s.node) not in self.inline:
                self.node_name(s.node)
            elif isinstance(s, If):
                self._name_in_order(s.then)
                self._name_in_order(s.other)
                for v in pending:
                    self._name_var(v)
                pending = []
            elif isinstance(s, For):
                self._name_in_order(s.body)
        for v in pending:
            self._name_var(v)

    def _reads_text(self, e: Any) -> set[str]:
        out: set[str] = set()

        def visit(x: Any) -> None:
            if isinstance(x, Ref):
                out.add(self.lvalue(x))
            elif isinstance(x, Op) and id(x) in self.inline:
                for a in x.args:
                    visit(a)

        visit(e)
        return out

    def print(self) -> str:
        self.analyse()
        kept = {
            s.node.name
            for _, _, s in self._walk(self.fn.body)
            if isinstance(s, Let)
            and id(s.node) in self.live_nodes
            and id(s.node) not in self.inline
            and s.node.name
        }
        for v in self.fn.params:
            v.cname = self._unique(v.name)
        for v in self.fn.outs:  # an output named like a local that stays a local takes a suffix
            v.cname = self._unique(f"{v.name}_out" if v.name in kept else v.name)
        for _, _, s in self._walk(self.fn.body):
            if isinstance(s, Assign) and isinstance(s.value, Op) and s.value.name is None:
                fields = [step for step in s.target.path if isinstance(step, str)]
                self.field_names.setdefault(id(s.value), fields[-1] if fields else s.target.var.root().name)
        self._name_in_order(self.fn.body)
        body = [f"{INDENT}(void){v.cname};" for v in self.fn.params if id(v) not in self.live_vars]
        body += self.block(self.fn.body, 1)
        head = _wrap(signature(self.fn), "")
        return f"{comment(self.fn.comment)}\n{head}\n{{\n" + "\n".join(body) + "\n}\n"


def _base_name(x: Any) -> str | None:
    """The Python name a node or variable was bound to, before its per-line number."""
    return getattr(x, "base_name", None) or x.name


def _writes(s: Any) -> set[int]:
    if isinstance(s, Assign):
        return {id(s.target.var.root())}
    if isinstance(s, Call):
        return {id(o.root()) for o in s.outs}
    if isinstance(s, If):
        return set().union(*(_writes(x) for x in (*s.then.stmts, *s.other.stmts)))
    if isinstance(s, For):
        return set().union(*(_writes(x) for x in s.body.stmts))
    return set()


def _wrap(line: str, pad: str, width: int = 110) -> str:
    """Break a long statement: before the last & / | that fits (the shallowest), else after a
    comma (the shallowest that fits, one level deeper allowed for a fuller line)."""
    cont = pad + INDENT * 2
    out: list[str] = []
    rest = line
    limit = width
    while len(rest) > limit:
        comma, comma_depth, depth = -1, 1 << 30, 0
        op, op_depth = -1, 1 << 30
        for i, ch in enumerate(rest[:limit]):
            if ch == "(":
                depth += 1
            elif ch == ")":
                depth -= 1
            elif ch == "," and i + 1 < len(rest) and depth <= comma_depth + 1:
                if depth <= comma_depth or i > comma:
                    comma, comma_depth = i + 1, min(depth, comma_depth)
            elif rest.startswith((" & ", " | "), i) and depth <= op_depth:
                op, op_depth = i, depth
        best = op if op > len(cont) and op_depth <= comma_depth else comma
        if best <= len(cont):
            break
        out.append(rest[:best].rstrip())
        rest = cont + rest[best:].lstrip()
        limit = width
    out.append(rest)
    return "\n".join(out)


def print_function(fn: Function) -> str:
    """The C definition of ``fn``."""
    return _FunctionPrinter(fn).print()


__all__ = ["BOOL", "INT", "print_function", "prototype", "signature"]
