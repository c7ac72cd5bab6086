"""Run mutmut over one module of the pure core against the fast tests that exercise it.

``python tools/mutate.py mavquad/charpoly.py`` (``make mutate MODULE=mavquad/charpoly.py``)
takes the module's test selection from ``[tool.mutmut.per_module]`` in ``pyproject.toml``,
puts its mutants in ``mutants/<module stem>/`` (so each module keeps its own results and
cache) and runs mutmut there; ``python tools/mutate.py mavquad/charpoly.py results`` lists
what survived. Everything else comes from ``[tool.mutmut]``. Not part of ``make test`` nor CI.
"""

from __future__ import annotations

import dataclasses
import sys
import tomllib
from pathlib import Path

import mutmut.configuration as mutmut_config
from mutmut.__main__ import cli


def main(argv: list[str]) -> int:
    if not argv:
        sys.stderr.write("usage: tools/mutate.py MODULE [mutmut command and arguments]\n")
        return 2
    module, rest = argv[0], argv[1:] or ["run", "--max-children", "2"]
    table = tomllib.loads(Path("pyproject.toml").read_text("utf-8"))["tool"]["mutmut"]
    per_module: dict[str, list[str]] = table.get("per_module", {})
    if module not in per_module:
        sys.stderr.write(f"error: {module} has no test selection in [tool.mutmut.per_module] "
                         f"(known: {', '.join(sorted(per_module))})\n")
        return 2
    base = mutmut_config._load_config()
    mutants_dir = Path("mutants") / Path(module).stem
    cwd = Path.cwd().resolve()
    mutmut_config._config = dataclasses.replace(
        base, only_mutate=[module], pytest_add_cli_args_test_selection=per_module[module],
        mutants_dir=mutants_dir,
        resolved_mutated_source_paths=[(cwd / mutants_dir / p).resolve()
                                       for p in base.source_paths])
    cli.main(rest, prog_name="mutmut", standalone_mode=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
