"""Pickling the kernel's frozen dataclasses by their fields.

mypyc compiles a frozen dataclass into a class whose attributes cannot be set after it is
made, which is how ``pickle`` and ``copy`` rebuild a slotted dataclass; such classes define
``__reduce__`` as ``(cls, field_values(self))`` instead: rebuilt through ``__init__``, on
both the compiled and the pure-Python path.
"""

from __future__ import annotations

import dataclasses
from typing import Any

__all__ = ["field_values"]


def field_values(instance: Any) -> tuple[object, ...]:
    """The values of a dataclass instance's fields, in declaration order (its ``__init__``'s)."""
    return tuple(getattr(instance, field.name) for field in dataclasses.fields(instance))
