"""Every public callable is documented; a numpydoc Parameters section lists every argument."""

from __future__ import annotations

import importlib
import inspect
import re

import pytest

MODULES = ["airframe", "model", "charpoly", "kharitonov", "spread", "certify", "retention", "plant",
           "flown", "api", "stacks",
           "design", "response", "audit", "plots", "errors"]


def _public(modname: str) -> list[tuple[str, object]]:
    mod = importlib.import_module(f"mavquad.{modname}")
    return [(n, getattr(mod, n)) for n in getattr(mod, "__all__", [])
            if inspect.isfunction(getattr(mod, n)) or inspect.isclass(getattr(mod, n))]


@pytest.mark.parametrize("modname", MODULES)
def test_public_callables_have_docstrings(modname: str) -> None:
    missing = [n for n, obj in _public(modname) if not inspect.getdoc(obj)]
    assert not missing, f"mavquad.{modname}: undocumented {missing}"


@pytest.mark.parametrize("modname", MODULES)
def test_parameters_sections_are_complete(modname: str) -> None:
    problems = []
    for name, obj in _public(modname):
        doc = inspect.getdoc(obj) or ""
        if "Parameters\n----------" not in doc:
            continue
        section = doc.split("Parameters\n----------", 1)[1]
        section = re.split(r"\n\n[A-Z][a-z]+\n-+", section)[0]
        target = obj.__init__ if inspect.isclass(obj) else obj
        try:
            params = inspect.signature(target).parameters
        except (TypeError, ValueError):
            continue
        for p in params:
            if p in ("self", "cls") or p.startswith("_"):
                continue
            if not re.search(rf"(^|[ ,]){re.escape(p)}\b", section, re.MULTILINE):
                problems.append(f"{name}({p})")
    assert not problems, f"mavquad.{modname}: undocumented arguments {problems}"
