"""Python objects around the generated C (through cffi), with the interfaces of the Python reference:
``c_encode`` like ``codec.encode``, ``CReceiver`` like ``receiver.Receiver``, ``CDeframer`` like
``serial.Deframer``.  The firmware-side nodes of ``busr bus stream`` are ``CReceiver``s; the
build is ``sil.protocol_build``."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import fields

from busr.protocol.codec import Encoded
from busr.protocol.receiver import RxConfig, RxState, status_report
from busr.protocol.spec import DLC, MAC, SERVO, THRUST, VALUE, Message
from sil import protocol_build


def _lib():
    m = protocol_build.load()
    return m.ffi, m.lib


def c_encode(msg: Message, values: Mapping[str, float | int], robot: int, counter: int = 0) -> Encoded:
    """Encode with the generated C encoder."""
    ffi, lib = _lib()
    phys = ffi.new(f"busr_{msg.c_name}_t *")
    for s in msg.values:
        v = values.get(s.name, 0) if s.role == MAC else values[s.name]
        setattr(phys, s.name, float(v) if s.role == VALUE else int(v))
    out = ffi.new("uint8_t[8]")
    clipped = getattr(lib, f"busr_{msg.c_name}_encode")(phys, robot, counter & 0xFF, out)
    return Encoded(bytes(out), int(clipped))


def c_decode(msg: Message, data: bytes) -> dict[str, float | int]:
    """Decode the user values with the generated C decoder."""
    ffi, lib = _lib()
    phys = ffi.new(f"busr_{msg.c_name}_t *")
    getattr(lib, f"busr_{msg.c_name}_decode")(ffi.from_buffer(bytes(data[:DLC]).ljust(DLC, b"\0")), phys)
    return {s.name: getattr(phys, s.name) for s in msg.values}


class CReceiver:
    """A firmware-side receiver node running the generated C."""

    def __init__(self, cfg: RxConfig) -> None:
        self.ffi, self.lib = _lib()
        self.cfg = cfg
        self._key = c_key(cfg.key) if cfg.key is not None else self.ffi.NULL
        self._cfg = self.ffi.new(
            "busr_rx_config_t *", (cfg.robot, cfg.timeout_us, cfg.max_delta, self._key, cfg.window)
        )
        self._st = self.ffi.new("busr_rx_state_t *")
        self.lib.busr_rx_init(self._st)
        self._thrust = self.ffi.new("int32_t[4]")
        self._servo = self.ffi.new("int32_t[4]")

    def frame(self, now_us: int, can_id: int, data: bytes) -> int:
        buf = self.ffi.from_buffer(bytes(data) or b"\0")
        return int(self.lib.busr_rx_frame(self._st, self._cfg, now_us & 0xFFFFFFFF, can_id, buf, len(data)))

    def poll(self, now_us: int) -> int:
        return int(self.lib.busr_rx_poll(self._st, self._cfg, now_us & 0xFFFFFFFF))

    def output_raw(self) -> tuple[list[int], list[int]]:
        self.lib.busr_rx_output(self._st, self._thrust, self._servo)
        return list(self._thrust), list(self._servo)

    def output(self) -> tuple[list[float], list[float]]:
        t, s = self.output_raw()
        return (
            [sig.physical(r) for sig, r in zip(THRUST.values, t, strict=True)],
            [sig.physical(r) for sig, r in zip(SERVO.values, s, strict=True)],
        )

    def status(self) -> bytes:
        out = self.ffi.new("uint8_t[8]")
        self.lib.busr_rx_status(self._st, self._cfg, out)
        return bytes(out)

    def sec_status(self, extra_flags: int = 0) -> bytes:
        out = self.ffi.new("uint8_t[8]")
        self.lib.busr_rx_sec_status(self._st, self._cfg, extra_flags, out)
        return bytes(out)

    def session(self, nonce: int) -> None:
        self.lib.busr_rx_session(self._st, nonce & 0xFFFFFFFF)

    def sec_tick(self) -> bytes:
        out = self.ffi.new("uint8_t[8]")
        self.lib.busr_rx_sec_tick(self._st, self._cfg, out)
        return bytes(out)

    def sec_mac(self, status: bytes, sec_status: bytes, sec_tick: bytes) -> bytes:
        out = self.ffi.new("uint8_t[8]")
        self.lib.busr_rx_sec_mac(self._st, self._cfg, bytes(status), bytes(sec_status), bytes(sec_tick), out)
        return bytes(out)

    def report(self, extra_flags: int = 0) -> list[tuple[int, bytes]]:
        """The status report of every 100 ms (busr.protocol.receiver.status_report)."""
        return status_report(self, extra_flags)

    @property
    def state(self) -> RxState:
        """A snapshot of the C state as an ``RxState`` (for field-by-field comparison): the C
        struct has the reference's fields, same names, same meaning."""
        values = {}
        for f in fields(RxState):
            v = getattr(self._st, f.name)
            if isinstance(v, int):
                values[f.name] = v
            else:  # a C array: bytes where the reference holds bytes, a list otherwise
                blank = getattr(_BLANK, f.name)
                values[f.name] = bytearray(v) if isinstance(blank, bytes | bytearray) else list(v)
        return RxState(**values)


_BLANK = RxState()


class CDeframer:
    """The generated C serial deframer."""

    def __init__(self) -> None:
        self.ffi, self.lib = _lib()
        self._d = self.ffi.new("busr_serial_deframer_t *")
        self.lib.busr_serial_init(self._d)

    def feed(self, byte: int) -> int:
        return int(self.lib.busr_serial_feed(self._d, byte))

    @property
    def can_id(self) -> int:
        return int(self._d.can_id)

    @property
    def data(self) -> bytes:
        return bytes(self._d.data)[: self._d.len]

    @property
    def count(self) -> list[int]:
        return list(self._d.rx.count)

    def feed_all(self, stream: bytes) -> list[tuple[int, int, bytes]]:
        out = []
        for b in stream:
            r = self.feed(b)
            if r != 0:
                out.append((r, self.can_id, self.data) if r == 1 else (r, 0, b""))
        return out


def c_frame_packet(can_id: int, data: bytes) -> bytes:
    """Serial framing with the generated C."""
    ffi, lib = _lib()
    out = ffi.new("uint8_t[]", 32)
    n = lib.busr_serial_frame(can_id, ffi.from_buffer(bytes(data) or b"\0"), len(data), out)
    return bytes(out)[:n]


class CFrameDeframer:
    """The generated C frame deframer (``busr_frame_rx_*``) over a buffer of ``cap`` COBS bytes."""

    def __init__(self, cap: int) -> None:
        self.ffi, self.lib = _lib()
        self._buf = self.ffi.new("uint8_t[]", cap)
        self._rx = self.ffi.new("busr_frame_rx_t *")
        self.lib.busr_frame_rx_init(self._rx, self._buf, cap)
        self._len = self.ffi.new("size_t *")
        self.payload = b""

    def feed(self, byte: int) -> int:
        r = int(self.lib.busr_frame_rx_feed(self._rx, byte, self._len))
        if r == 1:
            self.payload = bytes(self.ffi.buffer(self._buf, self._len[0]))
        return r

    @property
    def count(self) -> list[int]:
        return list(self._rx.count)


def c_encode_frame(payload: bytes) -> bytes:
    """COBS + CRC-16 framing of any payload with the generated C."""
    ffi, lib = _lib()
    out = ffi.new("uint8_t[]", len(payload) + len(payload) // 254 + 8)
    n = lib.busr_frame_encode(ffi.from_buffer(bytes(payload) or b"\0"), len(payload), out)
    return bytes(ffi.buffer(out, n))


def c_key(key: bytes):
    """A ``busr_cmac_key_t`` prepared by the generated C from a 16-byte key."""
    ffi, lib = _lib()
    k = ffi.new("busr_cmac_key_t *")
    lib.busr_cmac_init(k, ffi.from_buffer(bytes(key)))
    return k


def c_cmac(key: bytes, msg: bytes) -> bytes:
    """The full AES-128-CMAC of ``msg`` with the generated C."""
    ffi, lib = _lib()
    out = ffi.new("uint8_t[16]")
    lib.busr_cmac(c_key(key), ffi.from_buffer(bytes(msg) or b"\0"), len(msg), out)
    return bytes(out)


def c_aes128(key: bytes, block: bytes) -> bytes:
    ffi, lib = _lib()
    out = ffi.new("uint8_t[16]")
    lib.busr_aes128_encrypt(c_key(key), ffi.from_buffer(bytes(block)), out)
    return bytes(out)


def c_auth_sign(key: bytes, robot: int, nonce: int, fv: int, thrust: bytes, servo: bytes) -> bytes:
    """The AUTH_CMD frame of a step, signed by the generated C."""
    ffi, lib = _lib()
    out = ffi.new("uint8_t[8]")
    lib.busr_auth_cmd_sign(c_key(key), robot, nonce, fv, ffi.from_buffer(thrust), ffi.from_buffer(servo), out)
    return bytes(out)
