"""Transports and commands of the thruster/servo protocol: the python-can bus (``can_bus``), the
bus-in-the-loop stream (``stream``) and the ``busr bus`` / ``busr protocol`` commands (``cli``).
The protocol itself (spec, codec, receiver, framing) is ``busr.protocol``; see docs/protocol.md."""
