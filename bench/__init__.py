"""Benchmarks printing JSON; run as modules, e.g. ``python -m bench.modelgen``."""

from __future__ import annotations

import sys
from collections.abc import Callable

from modelgen.errors import HzdsynthError


def run(main: Callable[[], int], name: str, model: str = "biped3d") -> int:
    """Run a bench's ``main``; stale or broken inputs end it with one line on stderr.

    A stored gait, orbit or design made for another build or another upstream file is
    refused by its loader before any timing starts; the line names the file and the
    ``synth`` command that refreshes it.
    """
    try:
        return main()
    except HzdsynthError as exc:
        refresh = getattr(exc, "refresh", None)
        hint = f" (refresh: synth {refresh} {model})" if refresh else ""
        print(f"{name}: stale or invalid input: {exc}{hint}", file=sys.stderr)
        return 2
