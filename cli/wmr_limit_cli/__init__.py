"""The ``wmr-limit`` command line: a thin typer layer over :mod:`wmr_limit`."""

from __future__ import annotations
