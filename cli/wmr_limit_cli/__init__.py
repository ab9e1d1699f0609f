"""The ``wmr-limit`` command line: a thin typer layer over :mod:`wmr_limit`."""

from __future__ import annotations

import sys
import warnings

# What ``import wmr_limit`` warns of (a pure-Python kernel it did not ask for, see
# wmr_limit.kernel) is one line on standard error, as the CLI's other messages.
with warnings.catch_warnings(record=True) as _caught:
    warnings.simplefilter("always")
    import wmr_limit  # noqa: F401
for _warning in _caught:
    print(f"wmr-limit: warning: {_warning.message}", file=sys.stderr)
