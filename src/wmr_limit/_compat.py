"""What differs between the Pythons the project supports (CPython 3.10 to 3.13), in one place.

``tomllib`` is in the standard library from 3.11; on 3.10 its original, ``tomli`` (the same API:
``loads``, ``load``, ``TOMLDecodeError``), stands in.  Every module that parses TOML imports it
from here: ``from wmr_limit._compat import tomllib``.
"""

from __future__ import annotations

import sys

if sys.version_info >= (3, 11):
    import tomllib
else:
    import tomli as tomllib

__all__ = ["tomllib"]
