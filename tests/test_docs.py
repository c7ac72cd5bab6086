"""The documentation site (``docs/``, ``make docs``): it builds offline with no warning, every
public name of both packages has its API page under its top-level name, and every guide is in
the table of contents.

The site is built once per test run (also across xdist workers), from a copy of ``docs/``: the
build writes the API reference's generated pages into its source, and the work tree is left
alone. Sphinx runs in a subprocess, as ``make docs`` runs it, with warnings as errors.
"""

from __future__ import annotations

import html
import inspect
import re
import shutil
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

import mavquad
import sitl_bridge

REPO = Path(__file__).resolve().parents[1]
DOCS = REPO / "docs"
PACKAGES = {"sitl_bridge": sitl_bridge, "mavquad": mavquad}


def _build(root: Path) -> dict[str, Any]:
    src = root / "docs"
    shutil.copytree(DOCS, src, ignore=shutil.ignore_patterns("_build", "generated"))
    out = root / "html"
    res = subprocess.run([sys.executable, "-m", "sphinx", "-W", "--keep-going", "-q", "-b", "html",
                          "-d", str(root / "doctrees"), str(src), str(out)],
                         cwd=REPO, capture_output=True, text=True, timeout=600, check=False)
    return {"returncode": res.returncode, "stdout": res.stdout, "stderr": res.stderr,
            "html": str(out)}


@pytest.fixture(scope="module")
def site(once_per_run: Callable[[str, Callable[[], Any]], Any],
         tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """The build's outcome: its exit code, its output and where the HTML is."""
    return once_per_run("docs_site", lambda: _build(tmp_path_factory.mktemp("docs")))


def _html(site: dict[str, Any]) -> Path:
    assert site["returncode"] == 0, site["stderr"][-4000:]
    return Path(site["html"])


def _public(pkg: str) -> list[str]:
    return [n for n in PACKAGES[pkg].__all__ if n != "__version__"]


def _text(page: Path) -> str:
    """The page's text, tags stripped and whitespace collapsed."""
    body = re.sub(r"<[^>]+>", " ", page.read_text(encoding="utf-8"))
    return " ".join(html.unescape(body).split())


def test_the_site_builds_offline_with_no_warning(site: dict[str, Any]) -> None:
    out = _html(site)
    assert "WARNING" not in site["stderr"], site["stderr"]
    assert "ERROR" not in site["stderr"], site["stderr"]
    assert (out / "index.html").is_file()
    assert (out / "reference" / "sitl_bridge.html").is_file()


@pytest.mark.parametrize("pkg", sorted(PACKAGES))
def test_every_public_name_has_its_api_page(site: dict[str, Any], pkg: str) -> None:
    generated = _html(site) / "reference" / "generated"
    for name in _public(pkg):
        page = generated / f"{pkg}.{name}.html"
        assert page.is_file(), f"no API page for {pkg}.{name}"
        assert f'id="{pkg}.{name}"' in page.read_text(encoding="utf-8"), f"{pkg}.{name}"
    assert {p.name for p in generated.glob(f"{pkg}.*.html")} == {
        f"{pkg}.{n}.html" for n in _public(pkg)}, "a page for a name that is not public"


@pytest.mark.parametrize("pkg", sorted(PACKAGES))
def test_names_are_documented_under_the_top_level_name(site: dict[str, Any], pkg: str) -> None:
    """Every anchor of the package is ``pkg.<public name>[.member]``, never an internal module
    path such as ``sitl_bridge.api.fly_design`` (those modules move)."""
    public = set(PACKAGES[pkg].__all__)
    ids = set()
    for page in (_html(site) / "reference").rglob("*.html"):
        ids |= set(re.findall(rf'id="({pkg}\.[^"]+)"', page.read_text(encoding="utf-8")))
    assert ids
    assert not {i for i in ids if i.split(".")[1] not in public}


def test_the_fly_design_page_shows_its_signature_and_docstring(site: dict[str, Any]) -> None:
    text = _text(_html(site) / "reference" / "generated" / "sitl_bridge.fly_design.html")
    assert re.search(r"sitl_bridge\.\s*fly_design\s*\(\s*design\s*:", text), "no signature"
    summary = inspect.getdoc(sitl_bridge.fly_design)
    assert summary
    # its summary line, inline literals and all (whitespace aside: tags were stripped)
    assert "".join(summary.split("\n\n")[0].replace("``", "").split()) in "".join(text.split())
    for section in ("Parameters", "Returns", "Raises"):
        assert section in text


def test_every_guide_is_in_the_table_of_contents(site: dict[str, Any]) -> None:
    """Each Markdown page of docs/ (guides, lab pages) and each reference page is linked from
    the index's navigation."""
    index = (_html(site) / "index.html").read_text(encoding="utf-8")
    pages = [p for p in DOCS.rglob("*") if p.suffix in (".md", ".rst")
             and not {"generated", "_templates", "_build"} & set(p.relative_to(DOCS).parts)]
    assert len(pages) >= 14
    for page in pages:
        rel = page.relative_to(DOCS).with_suffix(".html").as_posix()
        if rel != "index.html":
            assert f'href="{rel}"' in index, f"{rel} is not in the table of contents"
