"""Print the receiver's rules as C99: the Python functions ``receiver.C_FUNCTIONS`` -> C text.

The rules are written once, in ``busr/protocol/receiver.py``: they run there as the Python model
and this module reads their source (``inspect`` + ``ast``) and prints the same functions in C
(same names less the leading underscore, ``rx_*`` and ``_rx_*`` as the public ``busr_rx_*``;
docstrings and ``#`` comments as C comments).  So a rule changed in the Python is changed in
``busr_rx.c``, which holds nothing else.

The subset (anything else is refused with a ``SubsetError`` naming the line):

- parameters and return annotated with ``busr.protocol.cint`` types (``u8 u32 i32 uint sint
  Result bool size``, ``Ref[T]`` a pointer to one T, ``Frame`` a frame's bytes and ``Bytes``
  bytes, read only, ``Out`` a frame's bytes and ``Codes`` four int32_t codes, written);
  ``st: RxState`` (const when the function and its callees never write it), ``cfg: RxConfig``
  (const); ``-> None`` is void;
- locals declared by an annotated assignment (``d: uint = ...``; ``fv: Ref[u32] = [0]``;
  ``payload: Buf = bytearray(n)``, a byte buffer whose C bytes start undefined, so each is
  written before it is read, which the proof checks; a message's raw struct, see below) and loop
  variables (unsigned), all declared at the top of the C function;
- statements: assignment (one target: a local, ``st.f``, ``st.f[i]``, ``ref[0]``, ``out[i]``,
  ``buf[i]``, ``codes[i]``, ``raw.signal``), augmented assignment, ``if/elif/else``,
  ``for v in range([a,] b)``, ``while``, ``break``, ``continue``, ``return``, calls of other
  listed functions and of the primitives (``PRIMITIVES``, ``_pack``);
- expressions: int literals and True/False, the protocol constants (``CONSTANTS``), ``st.f``,
  ``cfg.f``, ``cfg.auth`` (a key is set), ``cmd.signal``, subscripts, ``+ - * // % << >> & | ^ ~``,
  unary ``-`` of a literal, ``not and or``, one comparison, ``a if c else b`` and calls.

Frames are read and written through the codec's raw structs (``busr_M_raw_t`` of
``busr_protocol.h``, one field per signal of message ``M``), as by hand:

- ``cmd: Raw = _unpack(M, data)`` (a ``Frame`` parameter, or a state byte array's tail
  ``st.a[o:]``) declares ``busr_M_raw_t cmd;`` and prints ``busr_M_unpack(data, &cmd);``
  (``&st->a[o]``); ``cmd.signal`` reads a raw value with the C type of its struct field (a signed
  signal sign-extended, ``int32_t``; a MAC ``uint64_t``, compared only).  An unpacked struct is read
  only;
- ``raw: Raw = _raw(M)``, a statement of the function's body (not in a block), declares
  ``busr_M_raw_t raw = {0};`` (every field zero); ``raw.signal = value`` sets a field (converted
  to its C type: the codec keeps its low bits) and ``_pack(M, raw, data)`` prints
  ``busr_M_pack(&raw, data);`` into an ``Out`` parameter or ``Buf`` local (all 8 bytes).  A struct
  being built is written only, each field once at most.

Arithmetic is C's: the Python must mask (``& U32``) where the C wraps, so both compute the same
integers; ``//`` and ``%`` only on unsigned operands.  The printer follows C's integer
promotions and writes a cast where a value is narrowed or changes signedness, so the C is free of
``-Wconversion``/``-Wsign-conversion`` warnings; a comparison of a signed with an unsigned value is
refused.
"""

from __future__ import annotations

import ast
import inspect
import io
import textwrap
import tokenize
from dataclasses import dataclass, field
from types import ModuleType

from busr.protocol.spec import Message
from codegen.protocol_harness import struct_fields


class SubsetError(ValueError):
    """A construct outside the translatable subset (the message names the line)."""


@dataclass(frozen=True)
class CType:
    c: str
    bits: int
    signed: bool
    ptr: bool = False
    kind: str = ""  # an array or pointer other than a Ref: frame, bytes, out, buf, codes, key


U8 = CType("uint8_t", 8, False)
U32 = CType("uint32_t", 32, False)
I32 = CType("int32_t", 32, True)
UINT = CType("unsigned", 32, False)
INT = CType("int", 32, True)
RES = CType("busr_rx_result_t", 32, False)
FRAME = CType("uint8_t", 8, False, True, "frame")  # const uint8_t data[BUSR_DLC]
BYTES = CType("uint8_t", 8, False, True, "bytes")  # const uint8_t *data (any length; a size_t says how many)
OUT = CType("uint8_t", 8, False, True, "out")  # uint8_t data[BUSR_DLC], written
BUF = CType("uint8_t", 8, False, True, "buf")  # a local uint8_t name[n]
CODES = CType("int32_t", 32, True, True, "codes")  # int32_t codes[4], written
KEY = CType("busr_cmac_key_t", 0, False, True, "key")  # cfg->key, passed to the CMAC C only
AT = CType("unsigned", 32, False, False, "at")  # a byte offset into the OUT argument before it
SIZE = CType("size_t", 64, False)
U64 = CType("uint64_t", 64, False)  # a field of more than 32 bits (a MAC), compared only
RAW = CType("", 0, False, False, "raw")  # a local `name: Raw = ...`: a message's busr_M_raw_t
C_TYPES = {"uint8_t": U8, "uint32_t": U32, "int32_t": I32, "unsigned": UINT, "int": INT}
RAW_TYPES = {"uint32_t": U32, "int32_t": I32, "uint64_t": U64}  # the fields of busr_M_raw_t
ANNOTATIONS = {
    **{"u8": U8, "u32": U32, "i32": I32, "uint": UINT, "sint": INT, "Result": RES, "bool": INT},
    "size": SIZE,
    **{"Frame": FRAME, "Bytes": BYTES, "Out": OUT, "Buf": BUF, "Codes": CODES, "Raw": RAW},
}
STATE = "busr_rx_state_t"
CONFIG = "busr_rx_config_t"

CONSTANTS = {
    "U32": "UINT32_MAX",
    "DLC": "BUSR_DLC",
    "BROADCAST": "BUSR_BROADCAST",
    "COUNTER_MODULO": "BUSR_COUNTER_MODULO",
    "CONTROL_PERIOD_US": "BUSR_CONTROL_PERIOD_US",
    "FRESH_BITS": "BUSR_FRESH_BITS",
    "EARLY_TICKS": "BUSR_FRESH_EARLY",
    "MAC_BYTES": "BUSR_MAC_BYTES",
    **{n: f"BUSR_{n}" for n in ("ESTOP_STOP", "ESTOP_RESET", "SEC_AUTH", "SEC_NO_SESSION")},
    **{f"WD_{n}": f"BUSR_WD_{n}" for n in ("WAITING", "ACTIVE", "EXPIRED")},
    **{f"FAULT_{n}": f"BUSR_FAULT_{n}" for n in ("ESTOP", "TIMEOUT", "REJECTED", "DROPPED")},
    **{n: f"BUSR_RX_{n}" for n in ("SLOTS", "CANDIDATES", "SLOT_BYTES", "MAC_PER_AUTH")},
    **{n: f"BUSR_RX_{n}" for n in ("MAC_PER_SLOT", "MAC_PER_PERIOD")},
}
"""Python constant (a module global, or an attribute of an imported module) -> its C macro; every
macro is an unsigned ``u`` literal in ``busr_protocol.h``.  The result codes (``ACCEPTED``,
``REJ_*``) map to the ``busr_rx_result_t`` enumerators by value."""

PRIMITIVES = {
    "frame_crc": ("busr_e2e_crc", (U32, FRAME), U8),
    "_mac_equal": ("busr_mac_equal", (BYTES, BYTES, SIZE), INT),
    "_secoc_mac": ("busr_secoc_mac", (KEY, U32, U32, U32, BYTES, SIZE, OUT, AT), None),
}
"""Python function of the protocol package -> (its C in the codec ``busr_protocol.c`` or the CMAC
``busr_cmac.c``, parameter types, result type; ``None``: void).  A ``KEY`` argument is ``cfg.key``;
an ``OUT`` argument is a ``Buf`` local or an ``Out`` parameter, the ``AT`` after it the offset the
C writes at (``&out[at]``).  Besides: ``M.can_id(robot)`` -> ``busr_M_can_id(robot)`` and
``_in_range(M, data)`` -> ``busr_M_in_range(data)`` for a message ``M`` of ``busr.protocol.spec``."""
MESSAGE_CALLS = {"can_id": ((U8,), U32), "_in_range": ((FRAME,), INT)}
UNPACK, ZERO, PACK = "_unpack", "_raw", "_pack"
"""``cmd: Raw = _unpack(M, data)``, ``raw: Raw = _raw(M)``, ``_pack(M, raw, data)``: a frame of
message ``M`` through its raw struct (``busr_M_unpack``, ``= {0}``, ``busr_M_pack``)."""


def _bytes(t: object) -> bool:
    """A byte array argument read by the callee (``Frame``, ``Bytes``, or written ``Out``/``Buf``)."""
    return t is FRAME or t is BYTES or t is OUT or t is BUF


def _ref(t: CType | None) -> bool:
    """A ``Ref`` local or parameter (a pointer to one integer)."""
    return t is not None and t.ptr and not t.kind


_BINOPS = {
    ast.Add: "+",
    ast.Sub: "-",
    ast.Mult: "*",
    ast.FloorDiv: "/",
    ast.Mod: "%",
    ast.LShift: "<<",
    ast.RShift: ">>",
    ast.BitAnd: "&",
    ast.BitOr: "|",
    ast.BitXor: "^",
}
_CMPOPS = {ast.Eq: "==", ast.NotEq: "!=", ast.Lt: "<", ast.LtE: "<=", ast.Gt: ">", ast.GtE: ">="}


@dataclass
class Val:
    """A printed C expression: its text, its C type (None: an integer literal adapting to its
    context, with ``value``), and whether it is atomic (needs no parentheses)."""

    text: str
    ctype: CType | None
    value: int | None = None
    atom: bool = True
    lit_text: str = ""  # a literal's spelling without suffix
    suffix: bool = True  # a number (``u`` where unsigned is wanted), not an enumerator
    readonly: bool = False  # a byte of a Frame

    def as_type(self, want: CType) -> str:
        """The text converted to ``want`` (a cast where C would narrow or change signedness)."""
        if self.ctype is None:
            assert self.value is not None
            if self.value < 0 and not want.signed:
                raise SubsetError(f"negative literal {self.value} where {want.c} is wanted")
            return self.lit_text + ("u" if self.suffix and not want.signed and want != RES else "")
        if not _needs_cast(self.ctype, want) or _fits(self.value, want):
            return self.text
        return f"({want.c}){self.text if self.atom else '(' + self.text + ')'}"

    def paren(self) -> str:
        return self.text if self.atom else f"({self.text})"


def _fits(value: int | None, t: CType) -> bool:
    """A constant C converts without a warning."""
    if value is None or t == RES:
        return False
    lo, hi = (-(1 << (t.bits - 1)), (1 << (t.bits - 1)) - 1) if t.signed else (0, (1 << t.bits) - 1)
    return lo <= value <= hi


def _needs_cast(src: CType, dst: CType) -> bool:
    if src == dst or (src == RES and dst == RES):
        return False
    if RES in (src, dst):
        return dst == RES or src.signed != dst.signed
    if src.signed == dst.signed:
        return src.bits > dst.bits
    return not (not src.signed and dst.signed and src.bits < dst.bits)


def _promote(t: CType) -> CType:
    return INT if t.bits < 32 or t == RES else t


def _arith(a: CType, b: CType) -> CType:
    a, b = _promote(a), _promote(b)
    if a.signed and b.signed:
        return INT
    return U32 if U32 in (a, b) else UINT


@dataclass
class Sig:
    """A listed function's C signature."""

    py: str
    c: str
    public: bool
    params: list[tuple[str, CType | str]]  # type, or "st" / "cfg"
    ret: CType | None
    node: ast.FunctionDef
    writes_st: bool = False


def c_name(py: str) -> tuple[str, bool]:
    """C name and linkage of a listed Python function: ``rx_f`` is the public ``busr_rx_f``, and so
    is ``_rx_f``, the rule of a public function whose Python ``rx_f`` (not printed) wraps it
    (returns what the rule writes into its ``Out``/``Codes`` parameters)."""
    if py.lstrip("_").startswith("rx_"):
        return "busr_" + py.lstrip("_"), True
    return py.lstrip("_"), False


@dataclass
class _Fn:
    sig: Sig
    locals: dict[str, CType] = field(default_factory=dict)
    bufs: dict[str, str] = field(default_factory=dict)  # Buf local -> its C length
    raws: dict[str, tuple[Message, bool]] = field(default_factory=dict)  # Raw local -> message, built
    written: set[str] = field(default_factory=set)  # the fields of built Raw locals set so far
    lines: list[str] = field(default_factory=list)


class Translator:
    """Prints the listed functions of one receiver module against the generated header."""

    def __init__(self, module: ModuleType, header: str) -> None:
        self.module = module
        self.source = inspect.getsource(module)
        self.tree = ast.parse(self.source)
        self.comments = _comments(self.source)
        self.line_bytes = [x.encode("utf-8") for x in self.source.splitlines()]
        self.header = header
        self.fields = {f.name: f for f in struct_fields(header, STATE)}
        self.cfg_fields = {f.name: f for f in struct_fields(header, CONFIG)}
        self.results = _result_codes(module)
        defs = {n.name: n for n in self.tree.body if isinstance(n, ast.FunctionDef)}
        self.sigs: dict[str, Sig] = {}
        for name in module.C_FUNCTIONS:
            if name not in defs:
                raise SubsetError(f"C_FUNCTIONS: {name} is not a function of {module.__name__}")
            self.sigs[name] = self._signature(defs[name])
        self._writes_st()

    def _spelling(self, node: ast.expr) -> str:
        """The source text of a one-line node (column offsets count UTF-8 bytes)."""
        if node.end_lineno != node.lineno or node.end_col_offset is None:
            return ""
        line = self.line_bytes[node.lineno - 1]
        return line[node.col_offset : node.end_col_offset].decode("utf-8")

    # ---- errors and signatures
    def err(self, node: ast.AST, what: str) -> SubsetError:
        line = getattr(node, "lineno", 0)
        text = self.source.splitlines()[line - 1].strip() if line else ""
        return SubsetError(f"{self.module.__name__} line {line}: {what}: {text}")

    def _ann(self, node: ast.expr | None) -> CType | str:
        if isinstance(node, ast.Name) and node.id in ANNOTATIONS:
            return ANNOTATIONS[node.id]
        if isinstance(node, ast.Name) and node.id in ("RxState", "RxConfig"):
            return "st" if node.id == "RxState" else "cfg"
        if (
            isinstance(node, ast.Subscript)
            and isinstance(node.value, ast.Name)
            and node.value.id == "Ref"
            and isinstance(node.slice, ast.Name)
            and node.slice.id in ANNOTATIONS
            and not ANNOTATIONS[node.slice.id].ptr
        ):
            t = ANNOTATIONS[node.slice.id]
            return CType(t.c, t.bits, t.signed, True)
        raise self.err(node or self.tree, "annotation outside busr.protocol.cint")

    def _signature(self, fn: ast.FunctionDef) -> Sig:
        a = fn.args
        if a.vararg or a.kwarg or a.kwonlyargs or a.defaults or a.posonlyargs or fn.decorator_list:
            raise self.err(fn, "only plain positional parameters")
        params = []
        for p in a.args:
            t = self._ann(p.annotation)
            if (t == "st") != (p.arg == "st") or (t == "cfg") != (p.arg == "cfg"):
                raise self.err(p, "the state is the parameter st: RxState, the config cfg: RxConfig")
            if t is BUF:
                raise self.err(p, "a Buf is a local (pass an Out parameter)")
            if t is RAW:
                raise self.err(p, "a Raw is a local (pass the frame: a Frame or Out parameter)")
            params.append((p.arg, t))
        ret = fn.returns
        rt = None if isinstance(ret, ast.Constant) and ret.value is None else self._ann(ret)
        if isinstance(rt, str) or (rt is not None and rt.ptr):
            raise self.err(fn, "a function returns an integer type or None")
        name, public = c_name(fn.name)
        return Sig(fn.name, name, public, params, rt, fn)

    def _writes_st(self) -> None:
        """Which functions write the state (directly, or by a callee): the others take it const."""
        direct = {n: _assigns_st(s.node) for n, s in self.sigs.items()}
        calls = {n: {c for c in _called(s.node) if c in self.sigs} for n, s in self.sigs.items()}
        changed = True
        while changed:
            changed = False
            for n in self.sigs:
                if not direct[n] and any(
                    direct[c] and self._passes_st(self.sigs[n].node, c) for c in calls[n]
                ):
                    direct[n] = changed = True
        for n, s in self.sigs.items():
            s.writes_st = direct[n]

    @staticmethod
    def _passes_st(fn: ast.FunctionDef, callee: str) -> bool:
        return any(
            isinstance(c, ast.Call)
            and isinstance(c.func, ast.Name)
            and c.func.id == callee
            and any(isinstance(x, ast.Name) and x.id == "st" for x in c.args)
            for c in ast.walk(fn)
        )

    # ---- the power-up state
    def init_function(self) -> str:
        """``busr_rx_init`` from the defaults of ``RxState``, whose fields must be those of
        ``busr_rx_state_t`` in the same order (scalars: their default; arrays: all zero)."""
        cls = next((n for n in self.tree.body if isinstance(n, ast.ClassDef) and n.name == "RxState"), None)
        if cls is None:
            raise SubsetError(f"{self.module.__name__}: no class RxState")
        decls = [n for n in cls.body if isinstance(n, ast.AnnAssign) and isinstance(n.target, ast.Name)]
        names = [n.target.id for n in decls if isinstance(n.target, ast.Name)]
        if names != list(self.fields):
            raise self.err(cls, f"RxState's fields {names} are not those of {STATE} {list(self.fields)}")
        blank = self.module.RxState()
        fn = _Fn(Sig("rx_init", "busr_rx_init", True, [("st", "st")], None, ast.FunctionDef()))
        body = []
        for n in decls:
            assert isinstance(n.target, ast.Name)
            f = self.fields[n.target.id]
            ctype = C_TYPES[f.ctype]
            if f.dims:
                if any(getattr(blank, f.name)):
                    raise self.err(n, f"{f.name}: an array starts all zero")
                zero = "0" if ctype.signed else "0u"
                dims = f.dims[1:-1] + ("u" if f.dims[1:-1].isdigit() else "")
                body += [f"    for (i = 0u; i < {dims}; i++) {{", f"        st->{f.name}[i] = {zero};"]
                body.append("    }")
            elif n.value is None:
                raise self.err(n, f"{f.name}: a field has a default")
            else:
                body.append(f"    st->{f.name} = {self._expr(fn, n.value).as_type(ctype)};")
        head = _c_comment("The power-up state: the defaults of RxState (busr/protocol/receiver.py).", "")
        return "\n".join([*head, f"void busr_rx_init({STATE} *st)", "{", "    unsigned i;", *body, "}"])

    # ---- functions
    def functions(self) -> list[str]:
        """The C text of every listed function, in listed order (callees first)."""
        out = []
        done: set[str] = set()
        for name, sig in self.sigs.items():
            for c in _called(sig.node):
                if c in self.sigs and c not in done:
                    raise self.err(sig.node, f"{c} is called before it is listed in C_FUNCTIONS")
            out.append(self._function(sig))
            done.add(name)
        return out

    def _decl(self, sig: Sig) -> str:
        ps = []
        for name, t in sig.params:
            if t == "st":
                ps.append(f"{'' if sig.writes_st else 'const '}{STATE} *st")
            elif t == "cfg":
                ps.append(f"const {CONFIG} *cfg")
            else:
                assert isinstance(t, CType)
                if t is FRAME:
                    ps.append(f"const uint8_t {name}[BUSR_DLC]")
                elif t is OUT:
                    ps.append(f"uint8_t {name}[BUSR_DLC]")
                elif t is CODES:
                    ps.append(f"int32_t {name}[4]")
                elif t is BYTES:
                    ps.append(f"const uint8_t *{name}")
                else:
                    ps.append(f"{t.c} *{name}" if t.ptr else f"{t.c} {name}")
        ret = "void" if sig.ret is None else sig.ret.c
        head = f"{'' if sig.public else 'static '}{ret} {sig.c}("
        lines, indent = [head], " " * len(head)
        for i, p in enumerate(ps):
            p += ", " if i + 1 < len(ps) else ")"
            if len(lines[-1]) + len(p.rstrip()) > 110 and lines[-1] != head:
                lines[-1] = lines[-1].rstrip()
                lines.append(indent)
            lines[-1] += p
        return "\n".join(lines)

    def _function(self, sig: Sig) -> str:
        fn = _Fn(sig)
        for name, t in sig.params:
            if isinstance(t, CType):
                fn.locals[name] = t
        body = list(sig.node.body)
        doc = ast.get_docstring(sig.node)
        if doc is not None:
            body = body[1:]
        self._declare(fn, body)
        head = [] if doc is None else _c_comment(doc, "")
        decls = sorted(
            ((n, t) for n, t in fn.locals.items() if n not in dict(sig.params)), key=lambda x: x[0]
        )
        dims = {n: f"[{fn.bufs[n]}]" if t is BUF else "[1]" if t.ptr else "" for n, t in decls}
        init = {n: " = {0}" if n in fn.raws and fn.raws[n][1] else "" for n, _ in decls}
        lines = [f"    {t.c} {n}{dims[n]}{init[n]};" for n, t in decls]
        self._block(fn, body, 1)
        return "\n".join([*head, self._decl(sig), "{", *lines, *fn.lines, "}"])

    def _declare(self, fn: _Fn, body: list[ast.stmt]) -> None:
        for node in (n for s in body for n in ast.walk(s)):
            if isinstance(node, ast.AnnAssign):
                if not isinstance(node.target, ast.Name) or node.value is None:
                    raise self.err(node, "a declaration is `name: type = value`")
                t = self._ann(node.annotation)
                if t is RAW:
                    t = self._declare_raw(fn, node, node.target.id, node.value, node in body)
                elif isinstance(t, str) or (t.kind and t is not BUF):
                    raise self.err(node, "a local is an integer, a Ref, a Buf or a Raw")
                if t is BUF:
                    v = node.value
                    if not (
                        isinstance(v, ast.Call)
                        and isinstance(v.func, ast.Name)
                        and v.func.id == "bytearray"
                        and len(v.args) == 1
                        and not v.keywords
                    ):
                        raise self.err(node, "a Buf is declared `name: Buf = bytearray(n)`")
                    n = self._expr(fn, v.args[0])
                    if n.ctype not in (None, UINT) or _has_call(v.args[0]):
                        raise self.err(node, "a Buf's length is a constant")
                    fn.bufs[node.target.id] = n.as_type(UINT)
                self._new_local(fn, node, node.target.id, t)
            elif isinstance(node, ast.For) and isinstance(node.target, ast.Name):
                if fn.locals.get(node.target.id, UINT) != UINT:
                    raise self.err(node, "a loop variable is unsigned")
                fn.locals[node.target.id] = UINT

    def _declare_raw(self, fn: _Fn, node: ast.AST, name: str, v: ast.expr, top: bool) -> CType:
        """``name: Raw = _unpack(M, data)`` or ``_raw(M)``: the local's ``busr_M_raw_t``."""
        call = v.func.id if isinstance(v, ast.Call) and isinstance(v.func, ast.Name) else ""
        nargs = {UNPACK: 2, ZERO: 1}.get(call)
        if not isinstance(v, ast.Call) or len(v.args) != nargs or v.keywords:
            raise self.err(node, "a Raw is declared `name: Raw = _unpack(M, data)` or `_raw(M)`")
        m = getattr(self.module, v.args[0].id, None) if isinstance(v.args[0], ast.Name) else None
        if not isinstance(m, Message):
            raise self.err(node, "a Raw's message is a message constant of busr.protocol.spec")
        if name in fn.raws:
            raise self.err(node, f"{name}: a Raw is declared once")
        if call == ZERO and not top:
            raise self.err(node, "_raw(M) is a statement of the function's body (its `= {0}` is at the top)")
        fn.raws[name] = (m, call == ZERO)
        return CType(f"busr_{m.c_name}_raw_t", 0, False, False, "raw")

    def _raw_field(self, fn: _Fn, node: ast.Attribute) -> Val | None:
        """``name.signal`` of a Raw local: its struct field and C type (None: not a Raw local)."""
        if not (isinstance(node.value, ast.Name) and node.value.id in fn.raws):
            return None
        m, _ = fn.raws[node.value.id]
        t = fn.locals[node.value.id]
        f = next((f for f in struct_fields(self.header, t.c) if f.name == node.attr), None)
        if f is None or f.ctype not in RAW_TYPES or f.dims:
            raise self.err(node, f"{m.name} has no signal {node.attr}")
        return Val(f"{node.value.id}.{node.attr}", RAW_TYPES[f.ctype])

    def _new_local(self, fn: _Fn, node: ast.AST, name: str, t: CType) -> None:
        if name in ("st", "cfg") or fn.locals.get(name, t) != t:
            raise self.err(node, f"{name} declared twice with different types")
        fn.locals[name] = t

    # ---- statements
    def _emit(self, fn: _Fn, depth: int, text: str, node: ast.AST | None = None) -> None:
        note = self.comments.get(getattr(node, "lineno", -1)) if node is not None else None
        fn.lines.append("    " * depth + text + (f" /* {note} */" if note else ""))

    def _block(self, fn: _Fn, body: list[ast.stmt], depth: int) -> None:
        for s in body:
            self._stmt(fn, s, depth)

    def _stmt(self, fn: _Fn, s: ast.stmt, depth: int) -> None:
        try:
            self._stmt1(fn, s, depth)
        except SubsetError as e:
            if " line " in str(e):
                raise
            raise self.err(s, str(e)) from None

    def _stmt1(self, fn: _Fn, s: ast.stmt, depth: int) -> None:
        if isinstance(s, ast.AnnAssign):
            assert isinstance(s.target, ast.Name) and s.value is not None
            if fn.locals.get(s.target.id) is BUF:
                return  # declared at the top; its C bytes start undefined: each is written before read
            if s.target.id in fn.raws:
                self._unpack(fn, s, depth)
                return
            self._assign(fn, s, s.target, s.value, depth)
        elif isinstance(s, ast.Assign):
            if len(s.targets) != 1:
                raise self.err(s, "one assignment target")
            self._assign(fn, s, s.targets[0], s.value, depth)
        elif isinstance(s, ast.AugAssign):
            self._augassign(fn, s, depth)
        elif isinstance(s, ast.If):
            self._if(fn, s, depth, "if")
        elif isinstance(s, ast.For):
            self._for(fn, s, depth)
        elif isinstance(s, ast.While) and not s.orelse:
            self._emit(fn, depth, f"while ({self._cond(fn, s.test)}) {{", s)
            self._block(fn, s.body, depth + 1)
            self._emit(fn, depth, "}")
        elif isinstance(s, ast.Return):
            self._return(fn, s, depth)
        elif isinstance(s, ast.Break):
            self._emit(fn, depth, "break;", s)
        elif isinstance(s, ast.Continue):
            self._emit(fn, depth, "continue;", s)
        elif (
            isinstance(s, ast.Expr)
            and isinstance(s.value, ast.Call)
            and isinstance(s.value.func, ast.Name)
            and s.value.func.id == PACK
            and PACK not in self.sigs
        ):
            self._pack(fn, s, s.value, depth)
        elif isinstance(s, ast.Expr) and isinstance(s.value, ast.Call):
            v = self._call(fn, s.value)
            self._emit(
                fn, depth, f"{v.text};" if v.ctype is None or fn.sig.ret is None else f"(void){v.text};", s
            )
        else:
            raise self.err(s, f"statement {type(s).__name__} outside the subset")

    def _return(self, fn: _Fn, s: ast.Return, depth: int) -> None:
        if fn.sig.ret is None:
            if s.value is not None:
                raise self.err(s, "a None function returns nothing")
            self._emit(fn, depth, "return;", s)
            return
        if s.value is None:
            raise self.err(s, "return needs a value")
        self._emit(fn, depth, f"return {self._expr(fn, s.value).as_type(fn.sig.ret)};", s)

    def _if(self, fn: _Fn, s: ast.If, depth: int, kw: str) -> None:
        if kw == "if":
            self._emit(fn, depth, f"if ({self._cond(fn, s.test)}) {{", s)
        else:
            fn.lines[-1] += f" else if ({self._cond(fn, s.test)}) {{"
            note = self.comments.get(s.lineno)
            if note:
                fn.lines[-1] += f" /* {note} */"
        self._block(fn, s.body, depth + 1)
        self._emit(fn, depth, "}")
        if len(s.orelse) == 1 and isinstance(s.orelse[0], ast.If):
            self._if(fn, s.orelse[0], depth, "elif")
        elif s.orelse:
            fn.lines[-1] += " else {"
            self._block(fn, s.orelse, depth + 1)
            self._emit(fn, depth, "}")

    def _for(self, fn: _Fn, s: ast.For, depth: int) -> None:
        it = s.iter
        if (
            s.orelse
            or not isinstance(s.target, ast.Name)
            or not isinstance(it, ast.Call)
            or not isinstance(it.func, ast.Name)
            or it.func.id != "range"
            or not 1 <= len(it.args) <= 2
            or it.keywords
        ):
            raise self.err(s, "a loop is `for v in range([start,] stop)`")
        v = s.target.id
        start = self._expr(fn, it.args[0]).as_type(UINT) if len(it.args) == 2 else "0u"
        stop = self._expr(fn, it.args[-1])
        self._compare_ok(s, Val(v, UINT), stop)
        self._emit(fn, depth, f"for ({v} = {start}; {v} < {stop.text}; {v}++) {{", s)
        self._block(fn, s.body, depth + 1)
        self._emit(fn, depth, "}")

    def _target(self, fn: _Fn, t: ast.expr) -> Val:
        if isinstance(t, ast.Attribute) and isinstance(t.value, ast.Name) and t.value.id in fn.raws:
            v = self._raw_field(fn, t)
            assert v is not None
            if not fn.raws[t.value.id][1]:
                raise self.err(t, f"{t.value.id} is an unpacked frame: read only")
            if v.text in fn.written:
                raise self.err(t, f"{v.text} is set once (a frame being built is written only)")
            fn.written.add(v.text)
            return v
        if isinstance(t, ast.Name):
            if t.id in fn.raws:
                raise self.err(t, f"{t.id}: a Raw's fields are assigned (`{t.id}.signal = value`)")
            if t.id not in fn.locals or fn.locals[t.id].ptr:
                raise self.err(t, f"{t.id}: assign to a local declared with `{t.id}: type = ...`")
            return Val(t.id, fn.locals[t.id])
        if isinstance(t, ast.Attribute | ast.Subscript):
            v = self._expr(fn, t)
            if v.readonly:
                raise self.err(t, "a Frame is read only")
            if not v.text.startswith("st->") and not (isinstance(t, ast.Subscript) and v.ctype is not None):
                raise self.err(t, "only the state, its arrays and Ref locals are assigned")
            return v
        raise self.err(t, "assignment target outside the subset")

    def _assign(self, fn: _Fn, s: ast.stmt, target: ast.expr, value: ast.expr, depth: int) -> None:
        if isinstance(target, ast.Name) and _ref(fn.locals.get(target.id)):
            if not (isinstance(value, ast.List) and len(value.elts) == 1):
                raise self.err(s, "a Ref local is set up as `[value]`")
            t = fn.locals[target.id]
            elem = self._expr(fn, value.elts[0]).as_type(CType(t.c, t.bits, t.signed))
            self._emit(fn, depth, f"{target.id}[0] = {elem};", s)
            return
        tv = self._target(fn, target)
        assert tv.ctype is not None
        self._emit(fn, depth, f"{tv.text} = {self._expr(fn, value).as_type(tv.ctype)};", s)

    def _augassign(self, fn: _Fn, s: ast.AugAssign, depth: int) -> None:
        t = s.target
        if isinstance(t, ast.Attribute) and isinstance(t.value, ast.Name) and t.value.id in fn.raws:
            raise self.err(s, "a frame being built is written only (`raw.signal = value`)")
        tv = self._target(fn, s.target)
        assert tv.ctype is not None
        b = self._expr(fn, s.value)
        v = self._binop(fn, s, tv, s.op, b)
        bitwise_const = isinstance(s.op, ast.BitOr | ast.BitXor) and _fits(b.value, tv.ctype)
        if v.ctype is not None and (bitwise_const or not _needs_cast(v.ctype, tv.ctype)):
            rhs = b.as_type(tv.ctype) if b.ctype is None else b.text
            self._emit(fn, depth, f"{tv.text} {_BINOPS[type(s.op)]}= {rhs};", s)
        else:
            self._emit(fn, depth, f"{tv.text} = {v.as_type(tv.ctype)};", s)

    # ---- expressions
    def _cond(self, fn: _Fn, node: ast.expr) -> str:
        return self._expr(fn, node).text

    def _expr(self, fn: _Fn, node: ast.expr) -> Val:
        if isinstance(node, ast.Constant) and type(node.value) in (int, bool):
            v = int(node.value)
            spelling = self._spelling(node) or str(v)
            lit = spelling if spelling.isdigit() or spelling.lower().startswith("0x") else str(v)
            return Val(lit + "u", None, v, lit_text=lit)
        if (
            isinstance(node, ast.UnaryOp)
            and isinstance(node.op, ast.USub)
            and isinstance(node.operand, ast.Constant)
        ):
            inner = self._expr(fn, node.operand)
            assert inner.value is not None
            return Val(f"-{inner.lit_text}", None, -inner.value, lit_text=f"-{inner.lit_text}")
        if isinstance(node, ast.Name):
            return self._name(fn, node)
        if isinstance(node, ast.Attribute):
            return self._attribute(fn, node)
        if isinstance(node, ast.Subscript):
            return self._subscript(fn, node)
        if isinstance(node, ast.BinOp) and type(node.op) in _BINOPS:
            return self._binop(fn, node, self._expr(fn, node.left), node.op, self._expr(fn, node.right))
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.Not):
            if _is_cfg_auth(node.operand):
                return Val("cfg->key == NULL", INT, atom=False)
            return Val(f"!{self._expr(fn, node.operand).paren()}", INT)
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.Invert):
            v = self._expr(fn, node.operand)
            if v.ctype is None:
                raise self.err(node, "~ of a bare literal (write the mask)")
            return Val(f"~{v.paren()}", _promote(v.ctype))
        if isinstance(node, ast.BoolOp):
            op = " && " if isinstance(node.op, ast.And) else " || "
            return Val(op.join(self._expr(fn, v).paren() for v in node.values), INT, atom=False)
        if isinstance(node, ast.Compare):
            return self._compare(fn, node)
        if isinstance(node, ast.IfExp):
            return self._ifexp(fn, node)
        if isinstance(node, ast.Call):
            return self._call(fn, node)
        raise self.err(node, f"expression {type(node).__name__} outside the subset")

    def _name(self, fn: _Fn, node: ast.Name) -> Val:
        if node.id in fn.raws:
            raise self.err(node, f"{node.id}: a Raw is read as {node.id}.signal or packed (_pack)")
        if node.id in fn.locals:
            if fn.locals[node.id].ptr:
                raise self.err(node, f"{node.id}: an array or Ref is subscripted or passed on")
            return Val(node.id, fn.locals[node.id])
        if node.id in ("st", "cfg"):
            raise self.err(node, f"{node.id} only as st.field / cfg.field or passed on")
        return self._constant(node, node.id, getattr(self.module, node.id, None))

    def _constant(self, node: ast.AST, name: str, value: object) -> Val:
        if isinstance(value, int) and self.results.get(name, (None, ""))[0] == value:
            c = self.results[name][1]
            return Val(c, None, value, lit_text=c, suffix=False)
        if isinstance(value, int) and name in CONSTANTS:
            return Val(CONSTANTS[name], UINT, value)
        raise self.err(node, f"{name}: not a local nor a constant of codegen.rx_c.CONSTANTS")

    def _attribute(self, fn: _Fn, node: ast.Attribute) -> Val:
        raw = self._raw_field(fn, node)
        if raw is not None:
            assert isinstance(node.value, ast.Name)
            if fn.raws[node.value.id][1]:
                raise self.err(node, f"{node.value.id} is a frame being built: written only")
            return raw
        base = node.value
        if isinstance(base, ast.Name) and base.id == "st":
            f = self.fields.get(node.attr)
            if f is None:
                raise self.err(node, f"{STATE} has no field {node.attr}")
            return Val(f"st->{node.attr}", None if f.dims else C_TYPES[f.ctype])
        if isinstance(base, ast.Name) and base.id == "cfg":
            if node.attr == "auth":
                return Val("cfg->key != NULL", INT, atom=False)
            f = self.cfg_fields.get(node.attr)
            if f is None or f.ctype not in C_TYPES:
                raise self.err(node, f"{CONFIG} has no integer field {node.attr}")
            return Val(f"cfg->{node.attr}", C_TYPES[f.ctype])
        if isinstance(base, ast.Name) and isinstance(getattr(self.module, base.id, None), ModuleType):
            return self._constant(node, node.attr, getattr(getattr(self.module, base.id), node.attr, None))
        raise self.err(node, "attribute outside st.f, cfg.f and module constants")

    def _subscript(self, fn: _Fn, node: ast.Subscript) -> Val:
        index = self._expr(fn, node.slice)
        if isinstance(node.value, ast.Name) and _bytes(fn.locals.get(node.value.id)):
            if index.ctype is not None and index.ctype.signed:
                raise self.err(node, "index of a signed type")
            idx = index.as_type(UINT) if index.ctype is None else index.text
            t = fn.locals[node.value.id]
            return Val(f"{node.value.id}[{idx}]", U8, readonly=t is FRAME or t is BYTES)
        if isinstance(node.value, ast.Name) and fn.locals.get(node.value.id) is CODES:
            if index.ctype is not None and index.ctype.signed:
                raise self.err(node, "index of a signed type")
            idx = index.as_type(UINT) if index.ctype is None else index.text
            return Val(f"{node.value.id}[{idx}]", I32)
        if isinstance(node.value, ast.Name) and _ref(fn.locals.get(node.value.id)):
            t = fn.locals[node.value.id]
            if index.value != 0:
                raise self.err(node, "a Ref is read and written as ref[0]")
            return Val(f"{node.value.id}[0]", CType(t.c, t.bits, t.signed))
        if not (isinstance(node.value, ast.Attribute) and isinstance(node.value.value, ast.Name)):
            raise self.err(node, "subscript outside st.array[i]")
        if node.value.value.id != "st" or node.value.attr not in self.fields:
            raise self.err(node, "subscript outside st.array[i]")
        f = self.fields[node.value.attr]
        if not f.dims:
            raise self.err(node, f"{node.value.attr} is not an array")
        if index.ctype is not None and index.ctype.signed and index.ctype != INT:
            raise self.err(node, "index of a signed type")
        idx = index.as_type(UINT) if index.ctype is None else index.text
        return Val(f"st->{f.name}[{idx}]", C_TYPES[f.ctype])

    def _binop(self, fn: _Fn, node: ast.AST, a: Val, op: ast.operator, b: Val) -> Val:
        sym = _BINOPS[type(op)]
        if a.ctype is None and b.ctype is None:
            assert a.value is not None and b.value is not None
            value = _fold(op, a.value, b.value)
            return Val(
                f"{a.paren()} {sym} {b.paren()}",
                None,
                value,
                atom=False,
                lit_text=f"({a.lit_text} {sym} {b.lit_text})",
            )
        if isinstance(op, ast.LShift | ast.RShift):
            t = _promote(a.ctype) if a.ctype is not None else UINT
            lt = a.as_type(t) if a.ctype is None else a.paren()
            rt = b.as_type(UINT) if b.ctype is None else b.paren()
            return Val(f"{lt if a.ctype is None else lt} {sym} {rt}", t, atom=False)
        t = _arith(a.ctype or b.ctype, b.ctype or a.ctype)  # type: ignore[arg-type]
        if isinstance(op, ast.FloorDiv | ast.Mod) and t.signed:
            raise self.err(node, "// and % only of unsigned values (C truncates, Python floors)")
        lt = a.as_type(t) if a.ctype is None else a.paren()
        rt = b.as_type(t) if b.ctype is None else b.paren()
        return Val(f"{lt} {sym} {rt}", t, atom=False)

    def _compare_ok(self, node: ast.AST, a: Val, b: Val) -> None:
        ta, tb = a.ctype, b.ctype
        if ta is None or tb is None:
            return
        pa, pb = _promote(ta), _promote(tb)
        signed_a = pa.signed and ta.bits == 32 and ta != RES
        signed_b = pb.signed and tb.bits == 32 and tb != RES
        if (signed_a and not pb.signed) or (signed_b and not pa.signed):
            raise self.err(node, "comparison of a signed with an unsigned value")

    def _compare(self, fn: _Fn, node: ast.Compare) -> Val:
        if len(node.ops) != 1 or type(node.ops[0]) not in _CMPOPS:
            raise self.err(node, "one comparison (==, !=, <, <=, >, >=) at a time")
        a, b = self._expr(fn, node.left), self._expr(fn, node.comparators[0])
        self._compare_ok(node, a, b)
        lt = a.paren() if a.ctype is not None else a.as_type(b.ctype or UINT)
        rt = b.paren() if b.ctype is not None else b.as_type(a.ctype or UINT)
        return Val(f"{lt} {_CMPOPS[type(node.ops[0])]} {rt}", INT, atom=False)

    def _ifexp(self, fn: _Fn, node: ast.IfExp) -> Val:
        a, b = self._expr(fn, node.body), self._expr(fn, node.orelse)
        if a.ctype is None and b.ctype is None and not a.suffix and not b.suffix:
            t = RES  # two result codes
        elif a.ctype is None and b.ctype is None:
            t = INT if _fits(a.value, INT) and _fits(b.value, INT) else UINT
        else:
            t = _arith(a.ctype or b.ctype, b.ctype or a.ctype)  # type: ignore[arg-type]
        cond = self._expr(fn, node.test)
        at = a.as_type(t) if a.ctype is None or _needs_cast(a.ctype, t) else a.paren()
        bt = b.as_type(t) if b.ctype is None or _needs_cast(b.ctype, t) else b.paren()
        return Val(f"{cond.paren()} ? {at} : {bt}", t, atom=False)

    def _message(self, node: ast.expr) -> str | None:
        """The C name of a message constant of ``busr.protocol.spec`` (None: not one)."""
        m = getattr(self.module, node.id, None) if isinstance(node, ast.Name) else None
        return m.c_name if isinstance(m, Message) else None

    def _byte_arg(self, fn: _Fn, arg: ast.expr, want: CType) -> str:
        """A byte array argument: a Frame, Bytes, Out parameter or Buf local (for Bytes also its
        tail ``data[k:]``; an Out or Buf where the callee writes)."""
        have = fn.locals.get(arg.id) if isinstance(arg, ast.Name) else None
        if want is OUT or want is BUF:
            if have is OUT or have is BUF:
                assert isinstance(arg, ast.Name)
                return arg.id
            raise self.err(arg, "the callee writes: pass an Out parameter or a Buf local")
        if isinstance(arg, ast.Name) and _bytes(have):
            return arg.id
        if (
            want is BYTES
            and isinstance(arg, ast.Subscript)
            and isinstance(arg.slice, ast.Slice)
            and arg.slice.upper is None
            and arg.slice.step is None
            and arg.slice.lower is not None
            and isinstance(arg.value, ast.Name)
            and _bytes(fn.locals.get(arg.value.id))
        ):
            return f"&{arg.value.id}[{self._expr(fn, arg.slice.lower).as_type(UINT)}]"
        raise self.err(arg, "pass a Frame or Bytes parameter on (as Bytes also its tail data[k:])")

    def _unpack(self, fn: _Fn, s: ast.AnnAssign, depth: int) -> None:
        """``cmd: Raw = _unpack(M, data)`` (``_raw(M)``: its ``= {0}`` is at the top)."""
        assert isinstance(s.target, ast.Name) and isinstance(s.value, ast.Call)
        m, built = fn.raws[s.target.id]
        if built:
            return
        data = self._frame(fn, s.value.args[1])
        self._emit(fn, depth, f"busr_{m.c_name}_unpack({data}, &{s.target.id});", s)

    def _frame(self, fn: _Fn, data: ast.expr) -> str:
        """A frame's data read by the codec: a Frame parameter ``data``, or the tail ``st.a[o:]``
        of a byte array of the state (``&st->a[o]``)."""
        if isinstance(data, ast.Name) and fn.locals.get(data.id) is FRAME:
            return data.id
        sl = data.slice if isinstance(data, ast.Subscript) else None
        base = data.value if isinstance(data, ast.Subscript) else None
        if (
            isinstance(sl, ast.Slice)
            and sl.lower is not None
            and sl.upper is None
            and sl.step is None
            and isinstance(base, ast.Attribute)
            and isinstance(base.value, ast.Name)
            and base.value.id == "st"
            and base.attr in self.fields
            and self.fields[base.attr].dims
            and self.fields[base.attr].ctype == "uint8_t"
        ):
            o = self._expr(fn, sl.lower)
            if o.ctype is not None and o.ctype.signed:
                raise self.err(data, "index of a signed type")
            return f"&st->{base.attr}[{o.as_type(UINT) if o.ctype is None else o.text}]"
        raise self.err(data, "a frame is a Frame parameter or a state byte array's tail st.a[o:]")

    def _pack(self, fn: _Fn, s: ast.stmt, node: ast.Call, depth: int) -> None:
        """``_pack(M, raw, data)``: ``busr_M_pack(&raw, data);`` into an Out parameter or a Buf."""
        if len(node.args) != 3 or node.keywords:
            raise self.err(node, "_pack(M, raw, data) of a message constant, its Raw and an Out or Buf")
        msg, raw, data = node.args
        m = getattr(self.module, msg.id, None) if isinstance(msg, ast.Name) else None
        if not (isinstance(raw, ast.Name) and raw.id in fn.raws) or fn.raws[raw.id][0] is not m:
            raise self.err(node, "_pack(M, raw, data) packs a Raw local of message M")
        if not (isinstance(data, ast.Name) and fn.locals.get(data.id) in (OUT, BUF)):
            raise self.err(node, "_pack writes an Out parameter or a Buf local")
        assert isinstance(m, Message)
        self._emit(fn, depth, f"busr_{m.c_name}_pack(&{raw.id}, {data.id});", s)

    def _primitive(self, fn: _Fn, node: ast.Call) -> Val | None:
        """A call of the codec's C (``PRIMITIVES``, ``MESSAGE_CALLS``); None: not one."""
        f, args = node.func, list(node.args)
        if isinstance(f, ast.Name) and f.id in (UNPACK, ZERO, PACK) and f.id not in self.sigs:
            what = "a statement" if f.id == PACK else "the value of a `name: Raw = ...` declaration"
            raise self.err(node, f"{f.id} is {what}")
        if isinstance(f, ast.Attribute) and f.attr in MESSAGE_CALLS and self._message(f.value):
            c, (params, ret) = f"busr_{self._message(f.value)}_{f.attr}", MESSAGE_CALLS[f.attr]
        elif isinstance(f, ast.Name) and f.id in MESSAGE_CALLS and args and self._message(args[0]):
            c, (params, ret) = f"busr_{self._message(args[0])}{f.id}", MESSAGE_CALLS[f.id]
            args = args[1:]
        elif isinstance(f, ast.Name) and f.id in PRIMITIVES and f.id not in self.sigs:
            c, params, ret = PRIMITIVES[f.id]
        else:
            return None
        if len(args) != len(params) or node.keywords:
            raise self.err(node, f"{c} takes {len(params)} positional arguments")
        out = []
        for t, arg in zip(params, args, strict=True):
            if _bytes(t):
                out.append(self._byte_arg(fn, arg, t))
            elif t is KEY:
                if not (isinstance(arg, ast.Attribute) and isinstance(arg.value, ast.Name)):
                    raise self.err(arg, "the key is cfg.key")
                if arg.value.id != "cfg" or arg.attr != "key":
                    raise self.err(arg, "the key is cfg.key")
                out.append("cfg->key")
            elif t is AT:
                at = self._expr(fn, arg)
                if at.value != 0:
                    out[-1] = f"&{out[-1]}[{at.as_type(UINT)}]"
            else:
                out.append(self._expr(fn, arg).as_type(t))
        return Val(f"{c}({', '.join(out)})", ret)

    def _call(self, fn: _Fn, node: ast.Call) -> Val:
        prim = self._primitive(fn, node)
        if prim is not None:
            return prim
        if not isinstance(node.func, ast.Name) or node.func.id not in self.sigs or node.keywords:
            raise self.err(node, "a call of a function listed in C_FUNCTIONS (positional arguments)")
        sig = self.sigs[node.func.id]
        if len(node.args) != len(sig.params):
            raise self.err(node, f"{sig.py} takes {len(sig.params)} arguments")
        args = []
        for (pname, t), arg in zip(sig.params, node.args, strict=True):
            if t in ("st", "cfg"):
                if not (isinstance(arg, ast.Name) and arg.id == t):
                    raise self.err(arg, f"{pname} is passed on as {t}")
                if t == "st" and sig.writes_st and not fn.sig.writes_st:
                    raise self.err(arg, "a function that does not write st calls one that does")
                args.append(t)
            elif _bytes(t):
                args.append(self._byte_arg(fn, arg, t))
            elif isinstance(t, CType) and t.ptr:
                if not (isinstance(arg, ast.Name) and _ref(fn.locals.get(arg.id)) and _ref(t)):
                    raise self.err(arg, f"{pname}: pass a Ref local")
                args.append(arg.id)
            else:
                assert isinstance(t, CType)
                args.append(self._expr(fn, arg).as_type(t))
        return Val(f"{sig.c}({', '.join(args)})", sig.ret)


def _fold(op: ast.operator, a: int, b: int) -> int:
    import operator

    f = {
        ast.Add: operator.add,
        ast.Sub: operator.sub,
        ast.Mult: operator.mul,
        ast.FloorDiv: operator.floordiv,
        ast.Mod: operator.mod,
        ast.LShift: operator.lshift,
        ast.RShift: operator.rshift,
        ast.BitAnd: operator.and_,
        ast.BitOr: operator.or_,
        ast.BitXor: operator.xor,
    }[type(op)]
    return int(f(a, b))


def _is_cfg_auth(node: ast.expr) -> bool:
    return (
        isinstance(node, ast.Attribute)
        and isinstance(node.value, ast.Name)
        and node.value.id == "cfg"
        and node.attr == "auth"
    )


def _assigns_st(fn: ast.FunctionDef) -> bool:
    def rooted(t: ast.expr) -> bool:
        while isinstance(t, ast.Attribute | ast.Subscript):
            t = t.value
        return isinstance(t, ast.Name) and t.id == "st"

    for n in ast.walk(fn):
        if isinstance(n, ast.Assign) and any(rooted(t) for t in n.targets):
            return True
        if isinstance(n, ast.AugAssign | ast.AnnAssign) and rooted(n.target):
            return True
    return False


def _has_call(node: ast.AST) -> bool:
    return any(isinstance(n, ast.Call) for n in ast.walk(node))


def _called(fn: ast.FunctionDef) -> list[str]:
    return [n.func.id for n in ast.walk(fn) if isinstance(n, ast.Call) and isinstance(n.func, ast.Name)]


def _result_codes(module: ModuleType) -> dict[str, tuple[int, str]]:
    """ACCEPTED, IGNORED, REJ_* -> (value, the C enumerator)."""
    out = {}
    for i, r in enumerate(module.RESULT_NAMES):
        out[r if r in ("ACCEPTED", "IGNORED") else "REJ_" + r] = (i, "BUSR_RX_" + r)
    return out


def _comments(source: str) -> dict[int, str]:
    """Line -> the text of the ``#`` comment on it."""
    out = {}
    for tok in tokenize.generate_tokens(io.StringIO(source).readline):
        if tok.type == tokenize.COMMENT and not tok.string.lstrip("# ").startswith(("noqa", "type:")):
            out[tok.start[0]] = tok.string.lstrip("#").strip().replace("*/", "* /").replace("``", "`")
    return out


def _c_comment(text: str, indent: str) -> list[str]:
    body = " ".join(text.split()).replace("*/", "* /").replace("``", "`")
    lines = textwrap.wrap(body, 100 - len(indent) - 3)
    if len(lines) == 1 and len(lines[0]) <= 100 - len(indent) - 6:
        return [f"{indent}/* {lines[0]} */"]
    out = [f"{indent}/* {lines[0]}"] + [f"{indent} * {x}" for x in lines[1:]]
    out[-1] += " */"
    return out


def rx_functions(module: ModuleType, header: str) -> list[str]:
    """The C text of ``module.C_FUNCTIONS`` (the receiver's rules) against ``header``."""
    return Translator(module, header).functions()


def rx_init(module: ModuleType, header: str) -> str:
    """The C text of ``busr_rx_init``: the defaults of ``module.RxState``."""
    return Translator(module, header).init_function()
