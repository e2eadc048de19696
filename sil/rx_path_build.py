"""The firmware's CAN receive path (``firmware/common/can_rx_path.c``) compiled for the host as a
cffi module, with the generated protocol C it calls, under the host's strict protocol flags: the
same translation unit the STM32F407 image links, so the bus model (``bus.rx_model``) runs the
firmware's own filters, STOP check, ring and overflow count."""

from __future__ import annotations

from functools import cache
from pathlib import Path
from types import ModuleType

from codegen.protocol_gen import render
from sil.cmodule import cached_module
from sil.protocol_build import CFLAGS

UNIT = Path(__file__).resolve().parent.parent / "firmware" / "common"

CDEF = """
typedef struct { uint32_t id; uint8_t len; uint8_t data[8]; } can_rx_frame_t;
typedef struct {
    uint32_t fr1; uint32_t fr2; uint8_t list_mode; uint8_t scale32; uint8_t fifo;
} can_rx_bank_t;
typedef struct {
    uint8_t robot;
    uint32_t head;
    uint32_t tail;
    uint32_t overflow;
    uint8_t stop_pending;
    uint32_t stops;
    ...;
} can_rx_path_t;
#define CAN_RX_RING ...
#define CAN_RX_BANKS ...
#define CAN_RX_FIFO_CMD ...
#define CAN_RX_FIFO_ESTOP ...
void can_rx_path_init(can_rx_path_t *p, uint8_t robot);
void can_rx_filter_banks(uint8_t robot, can_rx_bank_t banks[]);
int can_rx_filter_match(const can_rx_bank_t *banks, size_t n, uint32_t std_id, unsigned *fifo);
int can_rx_is_stop(uint8_t robot, uint32_t id, const uint8_t *data, size_t len);
int can_rx_isr_command(can_rx_path_t *p, uint32_t id, const uint8_t *data, size_t len);
int can_rx_isr_estop(can_rx_path_t *p, uint32_t id, const uint8_t *data, size_t len);
void can_rx_fifo_overrun(can_rx_path_t *p);
int can_rx_take_stop(can_rx_path_t *p, can_rx_frame_t *out);
int can_rx_pop(can_rx_path_t *p, can_rx_frame_t *out);
int can_rx_overflowed(can_rx_path_t *p);
"""


@cache
def load() -> ModuleType:
    """The compiled module (``.ffi``, ``.lib``)."""
    files = dict(render().files)
    for name in ("can_rx_path.c", "can_rx_path.h"):
        files[name] = (UNIT / name).read_text(encoding="utf-8")
    sources = sorted(n for n in files if n.endswith(".c"))
    preamble = '#include "can_rx_path.h"'
    _, _, module = cached_module("_busr_rx_path", files, sources, CDEF, preamble, CFLAGS, "rx_path")
    return module
