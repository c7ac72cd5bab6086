"""The public API of the design core: design, load and save, audit, spread.

What ``mavquad design|audit|spread`` do, as functions returning dataclasses (the CLI is a
thin layer over these). Errors are the exceptions of :mod:`mavquad.errors`, every one a
``ValueError`` with a one-line message naming the culprit; the CLI prints them.

Examples
--------
>>> import mavquad
>>> af = mavquad.Airframe.paper()
>>> round(float(af.b()[2]), 1)
2894.6
"""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from .airframe import Airframe
from .design import (
    DesignResult,
    LoadedDesign,
    SampledCheck,
    default_spec,
    design_from_dict,
    design_to_dict,
    run_design,
    sampled_check,
)
from .errors import DesignFileError
from .retention import DesignSpec

if TYPE_CHECKING:
    from .audit import Claim

__all__ = ["make_design", "save_design", "load_design", "audit_paper", "spread_check", "Spread",
           "write_atomic"]


def make_design(airframe: Airframe | None = None, *, spec: DesignSpec | None = None,
           samples: int = 100_000, seed: int = 0,
           progress: Callable[[str], None] | None = None, **options: Any) -> DesignResult:
    """Make a certified robust design, with the defaults of ``mavquad design``.

    Parameters
    ----------
    airframe : Airframe, optional
        The vehicle (default: Table I of the paper).
    spec : DesignSpec, optional
        A complete specification; when given, ``airframe`` and ``options`` are not used.
    samples : int
        Random members of the sampled check (the default 1e5 takes seconds to a minute).
    seed : int
        Seed of the sampled check.
    progress : callable, optional
        Called with one line of text per step of the design (it takes 10 s to a few minutes).
    options : dict
        Keyword arguments of :func:`mavquad.design.default_spec`: ``plant`` ("flown" or
        "ideal"), ``lag_s`` (s), ``rate_hz`` (Hz), ``delay_periods``, ``inertia_rel``,
        ``arm_rel`` (fractions), ``lag_range_s`` ((lo, hi) s), and those of
        :class:`~mavquad.retention.DesignSpec`: ``desired`` (rad/s), ``gamma`` (rad/s),
        ``radius`` (rad/s), ``fixed`` (gains), ``uncertainty``, ``limits`` (a stack's
        ranges, :func:`~mavquad.stacks.stack_limits`) and ``stack_loop`` (the loop a stack
        runs, :func:`~mavquad.stockloop.stack_loop`: ``mavquad design --stack px4`` is
        ``make_design(limits=stack_limits("px4"), stack_loop=stack_loop("px4"))``).

    Returns
    -------
    DesignResult
        Gains, box, certificate, sampled check, and ``statement`` (what is certified).
    """
    s = spec if spec is not None else default_spec(airframe or Airframe.paper(), **options)
    return run_design(s, samples=samples, seed=seed, progress=progress)


def write_atomic(path: str | Path, text: str) -> Path:
    """Write a text file completely or not at all (a temporary file renamed over it).

    Parameters
    ----------
    path : str or pathlib.Path
        Where to write; parent folders are made.
    text : str
        The content (UTF-8).
    """
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=p.parent, prefix=f".{p.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
        os.replace(tmp, p)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return p


def save_design(result: DesignResult, path: str | Path) -> Path:
    """Write a design as ``design.json`` (schema ``mavquad.design/2``), whole or not at all.

    Parameters
    ----------
    result : DesignResult
        What :func:`make_design` returned.
    path : str or pathlib.Path
        The file to write.

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    return write_atomic(path, json.dumps(design_to_dict(result), indent=2) + "\n")


def load_design(path: str | Path) -> LoadedDesign:
    """Read and validate a ``design.json`` (schema ``/2``, or ``/1`` made for the ideal plant).

    Parameters
    ----------
    path : str or pathlib.Path
        The design document.

    Returns
    -------
    LoadedDesign
        Gains, certified box, spec and the document itself (``doc``).

    Raises
    ------
    DesignFileError
        The file cannot be read, is not JSON, or is not a valid design (the message says which).
    """
    p = Path(path)
    try:
        doc = json.loads(p.read_text(encoding="utf-8"))
    except OSError as exc:
        raise DesignFileError(f"{p}: cannot read design: {exc.strerror}") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        where = f" (line {exc.lineno}: {exc.msg})" if isinstance(exc, json.JSONDecodeError) \
            else ""
        raise DesignFileError(f"{p}: not valid JSON{where}") from None
    return design_from_dict(doc, source=str(p))


def audit_paper(airframe: Airframe | None = None) -> list[Claim]:
    """Recompute every numerical claim of the paper (``mavquad audit``).

    Parameters
    ----------
    airframe : Airframe, optional
        Default Table I.

    Returns
    -------
    list of Claim
        ``id``, ``where`` (equation or figure), ``holds``, ``detail``, ``computed``.
    """
    from .audit import run_audit  # here: sympy (0.3 s of imports) is for the audit alone

    return run_audit(airframe)


@dataclass(frozen=True)
class Spread:
    """The sampled re-check of a design over its certified set (``mavquad spread``).

    Attributes
    ----------
    check : SampledCheck
        Worst retained shift (rad/s), worst residue real part (rad/s), violations.
    radius, gamma : float
        The design's requirement, rad/s.
    """

    check: SampledCheck
    radius: float
    gamma: float

    @property
    def ok(self) -> bool:
        """No sampled member broke the requirement."""
        return self.check.violations == 0


def spread_check(loaded: LoadedDesign, *, samples: int = 100_000, seed: int = 1) -> Spread:
    """Re-check a design by sampling its box x q-set (and physical set on the flown plant).

    Parameters
    ----------
    loaded : LoadedDesign
        From :func:`load_design`.
    samples : int
        Random members besides every vertex.
    seed : int
        Seed of the sample.

    Returns
    -------
    Spread
        The sampled check (worst retained shift and residue real part, rad/s; violations),
        with the design's radius and gamma (rad/s); ``ok`` when nothing broke them.
    """
    spec = loaded.spec()
    return Spread(sampled_check(spec, loaded.box, samples=samples, seed=seed), spec.radius,
                  spec.gamma)
