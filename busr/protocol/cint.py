"""C integer types of the receiver's rules (``busr.protocol.receiver``), for annotations only.

The rules ``receiver.C_FUNCTIONS`` run as Python and are printed as C by ``codegen.rx_c``; their
parameters, results and locals are annotated with these names, which say the C type (at run time
every one is a Python ``int``).  ``Ref[u32]`` is a one-element list standing for a C pointer
(an output argument); ``Frame`` the 8 bytes of a frame, read only;
``Bytes`` received bytes of any length (read only, their count a ``size``); ``Out`` the 8 bytes of a
frame the function writes (an output argument); ``Codes`` four raw codes it writes (an output
argument); ``Buf`` a local byte buffer (``payload: Buf = bytearray(n)``); ``Raw`` a message's raw
struct ``busr_M_raw_t``, its signals' raw values as attributes (``cmd: Raw = _unpack(M, data)``,
``raw: Raw = _raw(M)``).
"""

from __future__ import annotations

from types import SimpleNamespace

u8 = int  # uint8_t
u32 = int  # uint32_t
i32 = int  # int32_t
uint = int  # unsigned
sint = int  # int (a signed result, e.g. -1 for "none")
Result = int  # busr_rx_result_t
Ref = list  # Ref[u32]: a one-element list, the C pointer to a uint32_t
Frame = bytes  # a received frame's BUSR_DLC bytes: const uint8_t data[BUSR_DLC], read only
Bytes = bytes  # received bytes of any length (a size parameter says how many): const uint8_t *, read only
size = int  # size_t
Out = bytearray  # a frame's BUSR_DLC bytes written by the function: uint8_t data[BUSR_DLC]
Codes = list  # four raw codes written by the function: int32_t codes[4]
Buf = bytearray  # a local byte buffer, `name: Buf = bytearray(n)`: uint8_t name[n]
Raw = SimpleNamespace  # a message's raw struct busr_M_raw_t: raw.signal is the signal's raw value
