"""Log readers and writers behind one small interface (see :mod:`wmr_limit.io.base`)."""

from __future__ import annotations
