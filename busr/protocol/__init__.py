"""Thruster and servo command protocol as a pure model: the spec (``spec``), Python codec and E2E
protection, firmware-side receiver, COBS + CRC-16 serial framing, DBC export and the doc tables.
It imports nothing from ``codegen``, ``sil``, ``pil`` or ``bus``.  See docs/protocol.md."""
