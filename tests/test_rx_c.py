"""The receiver's rules written once: ``busr_rx.c`` prints them from ``busr/protocol/receiver.py``
(``codegen.rx_c``), so a rule changed in the Python changes the C and nothing else; the printer
refuses what it cannot print faithfully, naming the line."""

from __future__ import annotations

import difflib
import importlib.util
import inspect
import sys
import textwrap
from pathlib import Path
from types import ModuleType

import pytest

from busr.protocol import receiver
from codegen.protocol_gen import render
from codegen.rx_c import SubsetError, rx_functions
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
        (  # the e-stop's action read from its spec position (a mutated field name reads the counter)
            'action: uint = _field(ESTOP, "action", data)',
            'action: uint = _field(ESTOP, "counter", data)',
            "    action = ((uint32_t)data[1] >> 4) & 0xFu;",
            "    action = (uint32_t)data[1] & 0xFu;",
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
        c = "busr_" + name if name.startswith("rx_") else name.lstrip("_")
        assert f" {c}(" in text, c
    assert "static void free_slot(busr_rx_state_t *st, unsigned s, int applied)" in text
    assert "static int find_slot(const busr_rx_state_t *st, unsigned counter)" in text  # never writes st
    assert "void busr_rx_session(busr_rx_state_t *st, uint32_t nonce)" in text  # public, in the header


_PRELUDE = """
from __future__ import annotations
from busr.protocol.cint import Ref, Result, sint, u32, uint
from busr.protocol.receiver import RxConfig, RxState, RESULT_NAMES, SLOTS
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
