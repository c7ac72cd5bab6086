"""One shape checker for every matrix argument of the core (private)."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import ShapeError


def as_matrix(
    value: ArrayLike,
    name: str,
    shape: tuple[int | None, ...],
    *,
    dtype: type = float,
) -> NDArray[np.float64]:
    """Return ``value`` as an array of ``shape``, naming ``name`` in any error.

    ``None`` in ``shape`` accepts any length on that axis. Leading batch axes are not
    accepted here; batched callers pass their own shapes with ``None``.
    """
    try:
        arr: NDArray[np.float64] = np.asarray(value, dtype=dtype)
    except (TypeError, ValueError) as exc:
        raise ShapeError(f"{name} must be numeric, got {type(value).__name__}: {exc}") from exc
    if arr.ndim != len(shape) or any(
        want is not None and got != want for got, want in zip(arr.shape, shape, strict=False)
    ):
        want_txt = "x".join("n" if s is None else str(s) for s in shape) or "scalar"
        got_txt = "x".join(str(s) for s in arr.shape) or "scalar"
        raise ShapeError(f"{name} must have shape {want_txt}, got {got_txt}")
    if not np.all(np.isfinite(arr)):
        raise ShapeError(f"{name} must be finite, got {arr!r}")
    return arr
