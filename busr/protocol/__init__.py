"""Thruster and servo command protocol: the spec (``spec``), Python codec and E2E protection,
firmware-side receiver, serial framing, python-can transport, DBC export, bus-in-the-loop stream,
and the ``busr bus`` / ``busr protocol`` commands.  See docs/protocol.md."""
