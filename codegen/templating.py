"""The one Jinja2 set-up of every generated file: C skeletons, protocol C, PIL glue, exports."""

from __future__ import annotations

from pathlib import Path

import jinja2


def environment(*folders: Path | str) -> jinja2.Environment:
    """Templates looked up in ``folders`` in order (an override folder first), strict about
    undefined names, block tags leaving no blank lines, no HTML escaping."""
    return jinja2.Environment(
        loader=jinja2.ChoiceLoader([jinja2.FileSystemLoader(str(f)) for f in folders]),
        undefined=jinja2.StrictUndefined,
        keep_trailing_newline=True,
        trim_blocks=True,
        lstrip_blocks=True,
        autoescape=False,
    )
