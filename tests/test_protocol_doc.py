"""docs/protocol.md shows the spec as it is: its tables are the ones rendered from the spec."""

from __future__ import annotations

from pathlib import Path

from busr.protocol.doc import tables

DOC = Path(__file__).parent.parent / "docs" / "protocol.md"


def test_the_protocol_doc_tables_are_rendered_from_the_spec():
    assert tables() in DOC.read_text(encoding="utf-8"), (
        "docs/protocol.md is out of date: python -m busr.protocol.doc --write docs/protocol.md"
    )
