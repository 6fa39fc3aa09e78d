"""BLAS threads: one thread where small matrices or reproducibility call for it.

On small matrices (order 6 to 54: the variational kernels, the BMI's SDP data) BLAS
threads cost more than they give; and a sparse factorization (IPOPT's MUMPS) whose
reductions are split over threads may round differently with another core count. The
numerics that must give the same numbers on any machine, and the hot small-matrix
loops, run inside :func:`one_blas_thread` / :func:`blas_limited`.
"""

from __future__ import annotations

import contextlib
import functools
from collections.abc import Callable, Iterator
from typing import Any, TypeVar

from threadpoolctl import ThreadpoolController

__all__ = ["blas_limited", "one_blas_thread"]

_F = TypeVar("_F", bound=Callable[..., Any])
#: Built once: a ThreadpoolController scans the loaded libraries when created.
_controller: list[ThreadpoolController] = []


@contextlib.contextmanager
def blas_limited(threads: int = 1) -> Iterator[None]:
    """Limit BLAS to ``threads`` threads inside the block (restored on exit)."""
    if not _controller:
        _controller.append(ThreadpoolController())
    with _controller[0].limit(limits=threads, user_api="blas"):
        yield


def one_blas_thread(fn: _F) -> _F:
    """Run ``fn`` with BLAS limited to one thread (:func:`blas_limited`)."""

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        with blas_limited(1):
            return fn(*args, **kwargs)

    return wrapper  # type: ignore[return-value]
