"""The receiver's rules written once: ``busr_rx.c`` prints them from ``busr/protocol/receiver.py``
(``codegen.rx_c``), so a rule changed in the Python changes the C and nothing else; the printer
refuses what it cannot print faithfully, naming the line."""

from __future__ import annotations

import ast
import difflib
import importlib.util
import inspect
import re
import sys
import textwrap
from pathlib import Path
from types import ModuleType

import pytest

from busr.protocol import receiver
from busr.protocol.spec import SERVO, THRUST
from codegen.protocol_gen import render
from codegen.rx_c import SubsetError, c_name, rx_functions
from sil.protocol_build import compile_objects


def _module(path: Path, text: str) -> ModuleType:
    name = f"_rx_variant_{path.stem}"
    path.write_text(text, encoding="utf-8")
    spec = importlib.util.spec_from_file_location(name, path)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod  # inspect.getsource finds it
    spec.loader.exec_module(mod)
    return mod


def _mutant(tmp_path: Path, old: str, new: str) -> ModuleType:
    source = inspect.getsource(receiver)
    assert source.count(old) == 1, old
    return _module(tmp_path / "mutant.py", source.replace(old, new))


def _changed_lines(a: str, b: str) -> list[str]:
    return [
        d
        for d in difflib.unified_diff(a.splitlines(), b.splitlines(), lineterm="", n=0)
        if d[:1] in "+-" and d[:3] not in ("+++", "---")
    ]


@pytest.mark.parametrize(
    "old, new, c_old, c_new",
    [
        (  # the freshness window: a message exactly `window` ticks late is now refused
            "    if late > window:\n",
            "    if late >= window:\n",
            "    if (late > window) {",
            "    if (late >= window) {",
        ),
        (  # the purge of slots no longer ahead of the sequence
            "(d == 0 or d > cfg.max_delta)",
            "(d == 0 or d >= cfg.max_delta)",
            "        if (!slot_live(st, cfg, now_us, s) || (st->synced && "
            "((d == 0u) || (d > cfg->max_delta)))) {",
            "        if (!slot_live(st, cfg, now_us, s) || (st->synced && "
            "((d == 0u) || (d >= cfg->max_delta)))) {",
        ),
        (  # the length check of busr_rx_frame: a longer frame now passes it
            "    if n != DLC:\n",
            "    if n < DLC:\n",
            "    if (n != BUSR_DLC) {",
            "    if (n < BUSR_DLC) {",
        ),
        (  # the range check of the e-stop frame in the dispatch
            "if r == ACCEPTED and not _in_range(ESTOP, data):",
            "if r == ACCEPTED and _in_range(ESTOP, data):",
            "        if ((r == BUSR_RX_ACCEPTED) && !busr_estop_in_range(data)) {",
            "        if ((r == BUSR_RX_ACCEPTED) && busr_estop_in_range(data)) {",
        ),
        (  # the authenticated RESET's MAC: over bytes 1..2 instead of byte 1
            "_mac_ok(st, cfg, can_id, fv[0], data[1:], 1, data[2:])",
            "_mac_ok(st, cfg, can_id, fv[0], data[1:], 2, data[2:])",
            "            if (!mac_ok(st, cfg, can_id, fv[0], &data[1u], 1u, &data[2u])) {",
            "            if (!mac_ok(st, cfg, can_id, fv[0], &data[1u], 2u, &data[2u])) {",
        ),
        (  # AUTH_SYNC's MAC check: the MAC read from byte 3
            "_mac_ok(st, cfg, can_id, 0, data, 0, data[2:])",
            "_mac_ok(st, cfg, can_id, 0, data, 0, data[3:])",
            "    if (!mac_ok(st, cfg, can_id, 0u, data, 0u, &data[2u])) {",
            "    if (!mac_ok(st, cfg, can_id, 0u, data, 0u, &data[3u])) {",
        ),
        (  # AUTH_CMD's candidate loop: a thrust candidate exactly the timeout old is still tried
            "if _age(now_us, st.slot_thr_us[s * CANDIDATES + i]) >= cfg.timeout_us:",
            "if _age(now_us, st.slot_thr_us[s * CANDIDATES + i]) > cfg.timeout_us:",
            "        if (age(now_us, st->slot_thr_us[(s * BUSR_RX_CANDIDATES) + i]) >= cfg->timeout_us) {",
            "        if (age(now_us, st->slot_thr_us[(s * BUSR_RX_CANDIDATES) + i]) > cfg->timeout_us) {",
        ),
        (  # the status frame's counter rejects: the PAIR ones added instead of the DELAYED
            "    rej = _sat8(rej + _sat8(st.count[REJ_DELAYED]))\n",
            "    rej = _sat8(rej + _sat8(st.count[REJ_PAIR]))\n",
            "    rej = sat8(rej + sat8(st->count[BUSR_RX_DELAYED]));",
            "    rej = sat8(rej + sat8(st->count[BUSR_RX_PAIR]));",
        ),
        (  # the output's gating: thrust no longer zeroed while not live
            "        thrust[k] = st.thrust[k] if live else 0\n",
            "        thrust[k] = st.thrust[k]\n",
            "        thrust[k] = live ? st->thrust[k] : 0;",
            "        thrust[k] = st->thrust[k];",
        ),
        (  # the applied servo codes read from the candidate's raw struct (servo_2 twice)
            "    st.servo[2] = srv.servo_3\n",
            "    st.servo[2] = srv.servo_2\n",
            "    st->servo[2u] = srv.servo_3;",
            "    st->servo[2u] = srv.servo_2;",
        ),
        (  # the e-stop's action read from its raw struct (a mutated field name reads the counter)
            "    if cmd.action == ESTOP_STOP:",
            "    if cmd.counter == ESTOP_STOP:",
            "    if (cmd.action == BUSR_ESTOP_STOP) { /* never refused for its counter */",
            "    if (cmd.counter == BUSR_ESTOP_STOP) { /* never refused for its counter */",
        ),
        (  # the candidate a verified AUTH_CMD applies: its servo frame read from slot s's thrust half
            "srv: Raw = _unpack(SERVO, st.slot_data[slot + (CANDIDATES + j) * DLC :])",
            "srv: Raw = _unpack(SERVO, st.slot_data[slot + j * DLC :])",
            "    busr_servo_cmd_unpack(&st->slot_data[slot + ((BUSR_RX_CANDIDATES + j) * BUSR_DLC)], &srv);",
            "    busr_servo_cmd_unpack(&st->slot_data[slot + (j * BUSR_DLC)], &srv);",
        ),
        (  # the status frame's counter field: the SEC_STATUS counter instead
            "    raw.counter = st.status_counter\n",
            "    raw.counter = st.sec_counter\n",
            "    raw.counter = st->status_counter;",
            "    raw.counter = st->sec_counter;",
        ),
    ],
)
def test_one_rule_changed_in_the_python_changes_exactly_that_line_of_busr_rx_c(
    tmp_path, old, new, c_old, c_new
):
    base = render().files
    mutant = render(rx_module=_mutant(tmp_path, old, new)).files
    assert {n for n in base if base[n] != mutant[n]} == {"busr_rx.c"}
    assert _changed_lines(base["busr_rx.c"], mutant["busr_rx.c"]) == [f"-{c_old}", f"+{c_new}"]
    compile_objects(mutant, tmp_path / "build")  # and the changed C still builds warning-free


def test_the_printed_functions_are_the_listed_ones_with_the_c_names():
    text = render().files["busr_rx.c"]
    for name in receiver.C_FUNCTIONS:
        c, _ = c_name(name)
        assert f" {c}(" in text, c
    assert c_name("_rx_status") == ("busr_rx_status", True)  # the rule of the Python wrapper rx_status
    assert "static void free_slot(busr_rx_state_t *st, unsigned s, int applied)" in text
    assert "static int find_slot(const busr_rx_state_t *st, unsigned counter)" in text  # never writes st
    assert "void busr_rx_session(busr_rx_state_t *st, uint32_t nonce)" in text  # public, in the header


_PRELUDE = """
from __future__ import annotations
from busr.protocol.cint import Buf, Frame, Out, Raw, Ref, Result, sint, u32, uint
from busr.protocol.receiver import RxConfig, RxState, RESULT_NAMES, SLOTS, _pack, _raw, _unpack
from busr.protocol.spec import SEC_TICK, SERVO
"""


@pytest.mark.parametrize(
    "body, why",
    [
        ("def f(st: RxState) -> u32:\n    return sum(x for x in st.count)\n", "listed in C_FUNCTIONS"),
        ("def f(st: RxState) -> u32:\n    return [x for x in st.count][0]\n", "subscript outside"),
        ("def f(st: RxState) -> u32:\n    return max(st.tick, 3)\n", "listed in C_FUNCTIONS"),
        ("def f(x: u32) -> bool:\n    return 1 <= x <= 3\n", "one comparison"),
        ("def f(x: sint) -> sint:\n    return x // 2\n", "only of unsigned"),
        ("def f(x: sint, y: u32) -> bool:\n    return x < y\n", "signed with an unsigned"),
        ("def f(x: u32) -> u32:\n    y = x + 1\n    return y\n", "declared with"),
        ("def f(x: u32) -> u32:\n    return x & NOT_A_MACRO\n", "NOT_A_MACRO"),
        ("def f(st: RxState) -> None:\n    for v in st.count:\n        st.tick = v\n", "range"),
        ("def f(x: int) -> u32:\n    return x\n", "annotation"),
        ("def f(st: RxState) -> u32:\n    return st.no_such_field\n", "no field no_such_field"),
        ("def f(x: u32) -> u32:\n    try:\n        return x\n    finally:\n        pass\n", "Try"),
        ("def f(x: u32) -> u32:\n    return x if x else -1\n", "negative literal"),
        ("def f(x: u32) -> None:\n    b: Buf = [x]\n", "bytearray"),
        ("def f(b: Buf) -> None:\n    b[0] = 1\n", "a Buf is a local"),
        ("def f(x: u32, d: Out) -> u32:\n    return d\n", "subscripted or passed on"),
        ("def f(d: Out) -> None:\n    r: Raw = _raw(SEC_TICK)\n    r.nonce = 1\n", "no signal nonce"),
        ("def f(d: Frame) -> None:\n    c: Raw = _unpack(SERVO, d)\n    c.counter = 1\n", "read only"),
        ("def f(d: Out) -> u32:\n    r: Raw = _raw(SEC_TICK)\n    return r.tick\n", "written only"),
        ("def f(d: Out) -> None:\n    r: Raw = _raw(SEC_TICK)\n    r.tick = 1\n    r.tick = 2\n", "set once"),
        ("def f(d: Out) -> None:\n    r: Raw = _raw(SEC_TICK)\n    _pack(SERVO, r, d)\n", "of message M"),
        ("def f(d: Out, x: u32) -> None:\n    if x:\n        r: Raw = _raw(SEC_TICK)\n", "function's body"),
        ("def f(d: Frame) -> None:\n    _unpack(SERVO, d)\n", "declaration"),
        ("def f(d: Frame) -> u32:\n    c: Raw = _unpack(SERVO, d[1:])\n    return c.counter\n", "a frame is"),
    ],
)
def test_constructs_outside_the_subset_are_refused_naming_the_line(tmp_path, body, why):
    text = _PRELUDE + "NOT_A_MACRO = 3\nC_FUNCTIONS = ('f',)\n\n\n" + body
    mod = _module(tmp_path / "variant.py", text)
    header = render().files["busr_protocol.h"]
    with pytest.raises(SubsetError, match=why) as e:
        rx_functions(mod, header)
    lines = text.splitlines()
    first = lines.index(body.splitlines()[0]) + 1
    msg = str(e.value)
    named = [
        k
        for k in range(first, len(lines) + 1)
        if f" line {k}: " in msg and msg.endswith(lines[k - 1].strip())
    ]
    assert named, str(e.value)


def test_a_subset_function_prints_as_the_c_it_means(tmp_path):
    body = textwrap.dedent(
        '''
        def g(st: RxState, n: uint) -> u32:
            """Sum of the first n counts."""
            acc: u32 = 0
            for i in range(n):
                acc = (acc + st.count[i]) & U32  # wraps like the C
            st.fault |= 1
            return acc
        '''
    )
    mod = _module(tmp_path / "g.py", _PRELUDE + "U32 = 0xFFFFFFFF\nC_FUNCTIONS = ('g',)\n" + body)
    (c,) = rx_functions(mod, render().files["busr_protocol.h"])
    assert c == textwrap.dedent(
        """\
        /* Sum of the first n counts. */
        static uint32_t g(busr_rx_state_t *st, unsigned n)
        {
            uint32_t acc;
            unsigned i;
            acc = 0u;
            for (i = 0u; i < n; i++) {
                acc = (acc + st->count[i]) & UINT32_MAX; /* wraps like the C */
            }
            st->fault |= 1u;
            return acc;
        }"""
    )


def test_busr_rx_init_is_printed_from_rxstate_and_its_fields_must_be_the_c_structs(tmp_path):
    base = render().files["busr_rx.c"]
    old = "    mac_budget: int = MAC_PER_PERIOD  # CMACs left in this control period\n"
    mutant = render(rx_module=_mutant(tmp_path, old, old.replace("MAC_PER_PERIOD", "MAC_PER_AUTH"))).files
    assert _changed_lines(base, mutant["busr_rx.c"]) == [
        "-    st->mac_budget = BUSR_RX_MAC_PER_PERIOD;",
        "+    st->mac_budget = BUSR_RX_MAC_PER_AUTH;",
    ]
    extra = _mutant(tmp_path, old, old + "    extra: int = 0\n")
    with pytest.raises(SubsetError, match="are not those of busr_rx_state_t"):
        render(rx_module=extra)


def test_the_codes_are_read_from_the_spec_signals_in_order():
    """The rules name the thrust and servo signals one by one: the k-th code is the spec's k-th
    value, read from a raw struct unpacked from a frame of that message (``cmd: Raw = _unpack(M, ...)``)."""
    spec = {"thrust": ("THRUST", THRUST), "pend_thrust": ("THRUST", THRUST), "servo": ("SERVO", SERVO)}
    seen = 0
    for fn in ast.walk(ast.parse(inspect.getsource(receiver))):
        if not isinstance(fn, ast.FunctionDef):
            continue
        raws = {  # Raw local -> the message it is unpacked from
            a.target.id: a.value.args[0].id
            for a in ast.walk(fn)
            if isinstance(a, ast.AnnAssign)
            and isinstance(a.target, ast.Name)
            and isinstance(a.value, ast.Call)
            and isinstance(a.value.func, ast.Name)
            and a.value.func.id == "_unpack"
            and isinstance(a.value.args[0], ast.Name)
        }
        for a in ast.walk(fn):
            if not (isinstance(a, ast.Assign) and isinstance(a.value, ast.Attribute)):
                continue
            t, v = a.targets[0], a.value
            if not (isinstance(v.value, ast.Name) and v.value.id in raws and isinstance(t, ast.Subscript)):
                continue
            assert isinstance(t.value, ast.Attribute) and isinstance(t.slice, ast.Constant)
            py, msg = spec[t.value.attr]
            assert raws[v.value.id] == py, ast.unparse(a)
            assert v.attr == msg.values[t.slice.value].name, ast.unparse(a)
            seen += 1
    assert seen == 16  # on_thrust 4, on_servo 4, apply_pair 8
    assert len(THRUST.values) == len(SERVO.values) == 4


def test_the_public_functions_print_the_header_prototypes():
    """Every busr_rx_* of busr_rx.c has the prototype of busr_protocol.h, parameter type for type."""

    def protos(text: str) -> dict[str, list[str]]:
        found = re.findall(r"^(?:void|int|busr_rx_result_t) (busr_rx_\w+)\(([^)]*)\)", text, re.M)
        strip = lambda p: re.sub(r"\w+(?=(\[[^\]]*\])?$)", "", " ".join(p.split())).strip()  # noqa: E731
        return {name: [strip(p) for p in params.split(",")] for name, params in found}

    files = render().files
    printed, declared = protos(files["busr_rx.c"]), protos(files["busr_protocol.h"])
    assert len(printed) == 9 and printed == declared
    assert printed["busr_rx_output"] == ["const busr_rx_state_t *", "int32_t [4]", "int32_t [4]"]


def test_the_python_status_frames_are_the_codecs_encoding():
    """The status frames built field by field (``raw.signal = value``, ``_pack``) are the codec's
    pack of the same values."""
    from busr.protocol.codec import pack
    from busr.protocol.e2e import frame_crc
    from busr.protocol.spec import SEC_STATUS, STATUS

    st = receiver.RxState(fault=0x85, wd_state=2, status_counter=9, nonce=0xA1B2C3D4, session=1)
    st.count[receiver.REJ_STALE] = 300
    st.count[receiver.REJ_CRC] = 7
    st.count[receiver.REJ_MAC] = 2
    cfg = receiver.RxConfig(robot=3)
    raw = {"counter": 9, "wd_state": 2, "fault": 0x85, "rej_crc": 7, "rej_counter": 255}
    want = bytearray(pack(STATUS, raw))
    want[0] = frame_crc(STATUS.can_id(3), want)
    assert receiver.rx_status(st, cfg) == bytes(want)
    raw = {"counter": 0, "flags": 0, "nonce": 0xA1B2C3D4, "rej_mac": 2}
    want = bytearray(pack(SEC_STATUS, raw))
    want[0] = frame_crc(SEC_STATUS.can_id(3), want)
    assert receiver.rx_sec_status(st, cfg) == bytes(want)


def test_the_python_raw_structs_are_the_codecs_values():
    """``_unpack`` holds the codec's raw values (signed ones sign-extended, as ``busr_M_raw_t``),
    ``_pack`` writes the codec's bytes, and a raw struct of other fields is refused."""
    from busr.protocol.codec import pack, unpack
    from busr.protocol.spec import STATUS

    data = bytes([0x5A, 0x3C, 0xFF, 0x0F, 0x80, 0x01, 0xFE, 0x7F])
    for msg in (THRUST, SERVO, STATUS):
        cmd = receiver._unpack(msg, data)
        assert vars(cmd) == unpack(msg, data)
        out = bytearray(8)
        receiver._pack(msg, cmd, out)
        assert bytes(out) == pack(msg, unpack(msg, data))
    assert min(vars(receiver._unpack(SERVO, data)).values()) < 0  # sign-extended
    raw = receiver._raw(STATUS)
    assert set(vars(raw).values()) == {0}
    raw.countr = 1
    with pytest.raises(ValueError, match="STATUS"):
        receiver._pack(STATUS, raw, bytearray(8))
