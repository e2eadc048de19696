"""EVA harness of the generated protocol C (receiver, codec, serial deframer, AES-128/CMAC).

The receiver's state fields are read from the generated ``busr_protocol.h`` (its C struct
model), so a field added to ``busr_rx_state_t`` is covered without an edit: the harness starts
from any state satisfying the receiver invariant (every field any value of its type, the
candidate counts at most ``BUSR_RX_CANDIDATES``), feeds one frame (any id, length 0..8, any
bytes, any time) in plain and in authenticated mode (any key), runs the watchdog and the status
frames, and asserts the invariant again.  The codec's functions are found in the header too:
every ``busr_M_decode`` / ``_unpack`` / ``_in_range`` gets any 8 bytes, every ``_pack`` /
``_encode`` any raw or physical message.  The deframer is fed any byte sequence of any length
(a loop EVA analyses to its fixpoint), CMAC any key and any message up to ``CMAC_MAX_LEN``.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

INVARIANT = {"slot_nthr": "BUSR_RX_CANDIDATES", "slot_nsrv": "BUSR_RX_CANDIDATES"}
"""The receiver invariant beyond the field types: field -> its largest value."""

CMAC_MAX_LEN = 32
"""Longest CMAC message the analysis covers (the SecOC MAC input is 12 + 8 bytes)."""

_FIELD = re.compile(r"^\s*(?:const\s+)?(\w+)\s*(\*?)\s*(\w+)\s*((?:\[[^\]]+\])*)\s*;")


@dataclass(frozen=True)
class CField:
    ctype: str
    name: str
    dims: str  # "[BUSR_RX_SLOTS]" or ""
    pointer: bool


def struct_fields(header: str, name: str) -> list[CField]:
    """The fields of ``typedef struct { ... } name;`` in ``header``."""
    body = r"((?:(?!typedef struct).)*?)"  # this struct's own lines only
    m = re.search(r"typedef struct \{\n" + body + r"\n\} " + re.escape(name) + ";", header, re.S)
    if m is None:
        raise ValueError(f"busr_protocol.h has no struct {name}")
    out = []
    for line in m.group(1).splitlines():
        f = _FIELD.match(line.split("/*")[0])
        if f is not None:
            out.append(CField(f.group(1), f.group(3), f.group(4), bool(f.group(2))))
    return out


def messages(header: str) -> list[str]:
    """The codec's messages: every ``busr_M_decode`` the header declares."""
    return re.findall(r"^void busr_(\w+)_decode\(", header, re.M)


def checksums(header: str) -> list[str]:
    """The byte checksums the header declares (``uint16_t f(const uint8_t *data, size_t len)``)."""
    return re.findall(r"^uint16_t (busr_\w+)\(const uint8_t \*data, size_t len\);", header, re.M)


RX_CALLED = ("init", "session", "sec_status", "sec_tick", "sec_mac", "frame", "poll", "output", "status")
"""The receiver functions the harness calls (``busr_rx_init`` is the invariant's base case)."""


def protocol_harness(header: str) -> str:
    declared = re.findall(r"^\w+ busr_rx_(\w+)\(", header, re.M)
    new = sorted(set(declared) - set(RX_CALLED))
    if new:
        raise ValueError(
            f"busr_rx_{new[0]}: a receiver function the harness does not call (codegen.protocol_harness)"
        )
    state = struct_fields(header, "busr_rx_state_t")
    names = {f.name for f in state}
    missing = set(INVARIANT) - names
    if missing:
        raise ValueError(
            f"busr_rx_state_t has no field {sorted(missing)[0]} (codegen.protocol_harness.INVARIANT)"
        )
    lines = [
        "/* EVA harness of the protocol C: receiver, codec, deframer, CMAC for every input. */",
        '#include "__fc_builtin.h"',
        "#include <stddef.h>",
        "#include <stdint.h>",
        '#include "busr_protocol.h"',
        "",
        "static uint32_t any_u32(void) { return Frama_C_unsigned_int_interval(0u, 0xFFFFFFFFu); }",
        "static void any_bytes(void *p, size_t n) { Frama_C_make_unknown((char *)p, n); }",
        "",
        "/* Any receiver state inside the invariant. */",
        "static void invariant_state(busr_rx_state_t *st)",
        "{",
        "    unsigned i;",
        "    any_bytes(st, sizeof *st);",
    ]
    for f in state:
        if f.name in INVARIANT:
            lines += [
                f"    for (i = 0u; i < sizeof st->{f.name} / sizeof st->{f.name}[0]; i++) {{",
                f"        st->{f.name}[i] = (uint8_t)Frama_C_interval(0, {INVARIANT[f.name]});",
                "    }",
            ]
    lines += ["}", "", "static void check_invariant(const busr_rx_state_t *st)", "{", "    unsigned i;"]
    for f in state:
        if f.name in INVARIANT:
            lines += [
                f"    for (i = 0u; i < sizeof st->{f.name} / sizeof st->{f.name}[0]; i++) {{",
                f"        /*@ assert rx_invariant: st->{f.name}[i] <= {INVARIANT[f.name]}; */",
                "    }",
            ]
    lines += [
        "}",
        "",
        "/* One frame from any state inside the invariant, then the watchdog and the status frames. */",
        "static void receiver(const busr_cmac_key_t *key)",
        "{",
        "    busr_rx_state_t st;",
        "    busr_rx_config_t cfg;",
        "    uint8_t data[BUSR_DLC];",
        "    uint8_t out[BUSR_DLC];",
        "    int32_t thrust[4];",
        "    int32_t servo[4];",
        "    const uint32_t now = any_u32();",
        "    invariant_state(&st);",
        "    any_bytes(data, sizeof data);",
        "    cfg.robot = (uint8_t)Frama_C_interval(1, BUSR_MAX_ROBOT);",
        "    cfg.timeout_us = any_u32();",
        "    cfg.max_delta = (uint8_t)Frama_C_interval(1, 15);",
        "    cfg.key = key;",
        "    cfg.window = (uint8_t)Frama_C_interval(1, BUSR_MAX_WINDOW);",
        "    (void)busr_rx_frame(&st, &cfg, now, any_u32(), data, (size_t)Frama_C_interval(0, BUSR_DLC));",
        "    check_invariant(&st);",
        "    (void)busr_rx_poll(&st, &cfg, any_u32());",
        "    check_invariant(&st);",
        "    busr_rx_output(&st, thrust, servo);",
        "    busr_rx_status(&st, &cfg, out);",
        "    busr_rx_sec_status(&st, &cfg, (uint8_t)Frama_C_interval(0, 255), out);",
        "    if (key != NULL) { /* the authenticated report: SEC_TICK, then SEC_MAC over the three */",
        "        uint8_t tick[BUSR_DLC];",
        "        uint8_t mac[BUSR_DLC];",
        "        busr_rx_sec_tick(&st, &cfg, tick);",
        "        busr_rx_sec_mac(&st, &cfg, out, data, tick, mac);",
        "    }",
        "    if (Frama_C_nondet(0, 1)) {",
        "        busr_rx_session(&st, any_u32());",
        "    }",
        "    check_invariant(&st);",
        "}",
        "",
        "/* Every codec function on any bytes and any message. */",
        "static void codec(void)",
        "{",
        "    uint8_t data[BUSR_DLC];",
        "    const uint8_t robot = (uint8_t)Frama_C_interval(0, 255);",
        "    const uint8_t counter = (uint8_t)Frama_C_interval(0, 255);",
        "    any_bytes(data, sizeof data);",
        "    (void)busr_frame_u64(data);",
        "    (void)busr_e2e_crc(any_u32(), data);",
    ]
    encoders: list[str] = []
    for m in messages(header):
        lines += [
            "    {",
            f"        busr_{m}_raw_t raw;",
            f"        busr_{m}_t msg;",
            f"        (void)busr_{m}_can_id(robot);",
            f"        busr_{m}_unpack(data, &raw);",
            f"        busr_{m}_decode(data, &msg);",
            f"        (void)busr_{m}_in_range(data);",
            "        any_bytes(&raw, sizeof raw);",
            f"        busr_{m}_pack(&raw, data);",
            "    }",
        ]
        encoders += [
            "    {",
            f"        busr_{m}_t msg;",
            "        any_bytes(&msg, sizeof msg);",
            f"        (void)busr_{m}_encode(&msg, robot, counter, data);",
            "    }",
        ]
    lines += [
        "}",
        "",
        "/* Every encoder on any physical message: every double any bit pattern, NaN and the",
        "   infinities included (an entry of its own, analysed with NaN and inf as values). */",
        "int encoders(void)",
        "{",
        "    uint8_t data[BUSR_DLC];",
        "    const uint8_t robot = (uint8_t)Frama_C_interval(0, 255);",
        "    const uint8_t counter = (uint8_t)Frama_C_interval(0, 255);",
        *encoders,
        "    return 0;",
        "}",
        "",
        "/* The deframers fed any bytes, any number of them (EVA's fixpoint covers every length). */",
        "static void serial(void)",
        "{",
        "    busr_serial_deframer_t d;",
        "    uint8_t wire[BUSR_SERIAL_MAX_WIRE];",
        "    uint8_t payload[BUSR_DLC];",
        "    busr_serial_init(&d);",
        "    any_bytes(d.buf, sizeof d.buf); /* any old content: only received bytes are read */",
        "    while (Frama_C_nondet(0, 1)) {",
        "        (void)busr_serial_feed(&d, (uint8_t)Frama_C_interval(0, 255));",
        "    }",
        "    any_bytes(payload, sizeof payload);",
        "    (void)busr_serial_frame(any_u32(), payload, (size_t)Frama_C_interval(0, 255), wire);",
        *[f"    (void){f}(payload, (size_t)Frama_C_interval(0, BUSR_DLC));" for f in checksums(header)],
        "}",
        "",
        f"/* AES-128 and CMAC: any key, any message of 0..{CMAC_MAX_LEN} bytes; SecOC MAC, signature. */",
        "static void cmac(busr_cmac_key_t *key)",
        "{",
        "    uint8_t raw[BUSR_KEY_BYTES];",
        f"    uint8_t msg[{CMAC_MAX_LEN}];",
        "    uint8_t mac[16];",
        "    uint8_t thr[BUSR_DLC];",
        "    uint8_t srv[BUSR_DLC];",
        "    uint8_t data[BUSR_DLC];",
        "    any_bytes(raw, sizeof raw);",
        "    any_bytes(msg, sizeof msg);",
        "    any_bytes(thr, sizeof thr);",
        "    any_bytes(srv, sizeof srv);",
        "    busr_cmac_init(key, raw);",
        "    busr_aes128_encrypt(key, msg, mac);",
        f"    busr_cmac(key, msg, (size_t)Frama_C_interval(0, {CMAC_MAX_LEN}), mac);",
        "    (void)busr_mac_equal(mac, msg, (size_t)Frama_C_interval(0, 16));",
        "    busr_secoc_mac(key, any_u32(), any_u32(), any_u32(), msg,",
        "                   (size_t)Frama_C_interval(0, BUSR_DLC), mac);",
        "    busr_auth_cmd_sign(key, (uint8_t)Frama_C_interval(0, 255), any_u32(), any_u32(), thr, srv,",
        "                       data);",
        "}",
        "",
        "int main(void)",
        "{",
        "    static busr_cmac_key_t key;",
        "    busr_rx_state_t first;",
        "    busr_rx_init(&first);",
        "    check_invariant(&first); /* the invariant's base case */",
        "    cmac(&key);",
        "    receiver(NULL);",
        "    receiver(&key);",
        "    codec();",
        "    serial();",
        "    return 0;",
        "}",
    ]
    return "\n".join(lines) + "\n"
