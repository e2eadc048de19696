"""The one struct model: controller dataclasses carry their C layout in field metadata.

A dataclass decorated ``@cstruct("busr_params", "comment")`` whose fields are declared with
``cfield(ctype, dims, comment)`` *is* the description of its C struct: ``describe(cls)``
gives the ``Struct`` that the header, the cffi declarations, the SIL/PIL layouts and the PIL
glue are all rendered from.  Field order is declaration order.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from functools import cache
from typing import Any

REAL = "busr_real"
INT = "int32_t"
MAXN = "BUSR_MAX_NEIGHBOURS"
"""Stands for the build's neighbour-slot count in ``dims``."""


@dataclass(frozen=True)
class Field:
    ctype: str  # REAL, INT or the C name of a nested struct
    name: str
    dims: tuple[int | str, ...] = ()  # MAXN stands for BUSR_MAX_NEIGHBOURS
    comment: str = ""
    nested: type | None = None  # the dataclass of a nested struct


@dataclass(frozen=True)
class Struct:
    name: str
    comment: str
    fields: tuple[Field, ...]
    cls: type


class CConstant(int):
    """An integer constant of the reference that the C spells by name (``#define``)."""

    c_name: str
    comment: str

    def __new__(cls, value: int, c_name: str, comment: str = "") -> CConstant:
        obj = super().__new__(cls, value)
        obj.c_name = c_name
        obj.comment = comment
        return obj


def cfield(ctype: str | type, dims: tuple[int | str, ...] = (), comment: str = "") -> Any:
    """A dataclass field with its C type, array dimensions and comment."""
    return dataclasses.field(metadata={"c": (ctype, tuple(dims), comment)})


def cstruct(cname: str, comment: str) -> Any:
    """Class decorator: the C name and comment of a struct-model dataclass."""

    def mark(cls: type) -> type:
        cls.__cstruct__ = (cname, comment)  # type: ignore[attr-defined]
        return cls

    return mark


def is_cstruct(obj: Any) -> bool:
    return hasattr(type(obj) if not isinstance(obj, type) else obj, "__cstruct__")


@cache
def describe(cls: type) -> Struct:
    """The C struct of a struct-model dataclass."""
    cname, comment = cls.__cstruct__  # type: ignore[attr-defined]
    out = []
    for f in dataclasses.fields(cls):
        if "c" not in f.metadata:
            raise TypeError(f"{cls.__name__}.{f.name}: declare it with busr.numeric.structs.cfield")
        ctype, dims, fcomment = f.metadata["c"]
        if isinstance(ctype, type):
            out.append(Field(describe(ctype).name, f.name, dims, fcomment, ctype))
        else:
            out.append(Field(ctype, f.name, dims, fcomment))
    return Struct(cname, comment, tuple(out), cls)


def nested_structs(s: Struct) -> list[Struct]:
    """Structs nested in ``s`` (depth first), then ``s``: declaration order for C."""
    out: list[Struct] = []
    for f in s.fields:
        if f.nested is not None:
            for n in nested_structs(describe(f.nested)):
                if n not in out:
                    out.append(n)
    out.append(s)
    return out


def resolved_dims(f: Field, max_neighbours: int) -> tuple[int, ...]:
    """``f.dims`` with MAXN replaced by the build's slot count."""
    return tuple(max_neighbours if d == MAXN else int(d) for d in f.dims)
