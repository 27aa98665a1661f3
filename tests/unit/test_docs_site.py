"""The manual (docs/ with mkdocs.yml) and the README front door hold together: every page of the
navigation exists and every page is in it, every relative link and image resolves to a file and
every anchor to a heading, the README stays short, and, when mkdocs is installed, the site builds
in strict mode."""

from __future__ import annotations

import re
import subprocess
import sys
import unicodedata
from pathlib import Path
from typing import Dict, Iterator, List, Set

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[2]
DOCS = ROOT / "docs"
README_MAX_LINES = 150

_FENCE = re.compile(r"^(```|~~~).*?^\1", re.M | re.S)
_CODE_SPAN = re.compile(r"`[^`\n]*`")
_LINK = re.compile(r"!?\[[^\]\n]*\]\(([^)\s]+)(?:\s+\"[^\"]*\")?\)")
_HEADING = re.compile(r"^(#{1,6})\s+(.+?)\s*#*\s*$", re.M)


def _slug(title: str) -> str:
    """The anchor of a heading as Python-Markdown's toc extension (mkdocs) makes it; GitHub's
    agrees for the plain-text headings linked to here."""
    text = _CODE_SPAN.sub(lambda m: m.group(0)[1:-1], title)
    text = unicodedata.normalize("NFKD", text).encode("ascii", "ignore").decode("ascii")
    text = re.sub(r"[^\w\s-]", "", text).strip().lower()
    return re.sub(r"[-\s]+", "-", text)


def _prose(text: str) -> str:
    """``text`` without fenced code blocks and code spans (links there are not links)."""
    return _CODE_SPAN.sub("", _FENCE.sub("", text))


def _anchors(path: Path) -> Set[str]:
    return {
        _slug(m.group(2))
        for m in _HEADING.finditer(_FENCE.sub("", path.read_text(encoding="utf-8")))
    }


def _relative_links(path: Path) -> Iterator[str]:
    for m in _LINK.finditer(_prose(path.read_text(encoding="utf-8"))):
        target = m.group(1)
        if re.match(r"^[a-z][a-z0-9+.-]*:", target):  # http:, https:, mailto:
            continue
        yield target


def broken_links(files: List[Path], root: Path = ROOT) -> List[str]:
    """Every relative link of ``files`` whose file does not exist or whose anchor names no heading
    (named relative to ``root``)."""
    bad = []
    anchors: Dict[Path, Set[str]] = {}
    for f in files:
        for target in _relative_links(f):
            name, _, anchor = target.partition("#")
            dest = (f.parent / name).resolve() if name else f.resolve()
            if not dest.is_file():
                bad.append(f"{f.relative_to(root)}: {target} (no such file)")
                continue
            if anchor and dest.suffix == ".md":
                if dest not in anchors:
                    anchors[dest] = _anchors(dest)
                if anchor not in anchors[dest]:
                    bad.append(f"{f.relative_to(root)}: {target} (no such heading)")
    return bad


def _nav_pages(nav: object) -> Iterator[str]:
    if isinstance(nav, str):
        yield nav
    elif isinstance(nav, list):
        for item in nav:
            yield from _nav_pages(item)
    elif isinstance(nav, dict):
        for value in nav.values():
            yield from _nav_pages(value)


def _pages() -> List[Path]:
    return sorted(DOCS.glob("*.md"))


def test_the_link_check_finds_a_missing_file_and_a_missing_heading(tmp_path):
    page = tmp_path / "page.md"
    (tmp_path / "other.md").write_text("# Other\n\n## A heading\n", encoding="utf-8")
    page.write_text(
        "# Page\n\n[ok](other.md#a-heading) [gone](nowhere.md) [wrong](other.md#b)\n"
        "`[in code](nowhere.md)` [site](https://example.org) [self](#page)\n",
        encoding="utf-8",
    )
    assert broken_links([page], root=tmp_path) == [
        "page.md: nowhere.md (no such file)",
        "page.md: other.md#b (no such heading)",
    ]


def test_headings_get_the_anchors_mkdocs_gives_them():
    assert (
        _slug("The velocity nMPC's direction of travel") == "the-velocity-nmpcs-direction-of-travel"
    )
    assert _slug("Metrics (`metrics.json`)") == "metrics-metricsjson"
    assert _slug("Chapter 5 — dynamical system") == "chapter-5-dynamical-system"


def test_every_nav_page_exists_and_every_page_is_in_the_nav():
    config = yaml.safe_load((ROOT / "mkdocs.yml").read_text(encoding="utf-8"))
    assert config["theme"]["name"] == "material" and config["strict"] is True
    nav = list(_nav_pages(config["nav"]))
    missing = [p for p in nav if not (DOCS / p).is_file()]
    assert missing == [], f"mkdocs.yml nav names pages that do not exist: {missing}"
    assert len(nav) == len(set(nav)), "a page is listed twice in the nav"
    outside = sorted(p.name for p in _pages() if p.name not in nav)
    assert outside == [], f"pages missing from the mkdocs.yml nav: {outside}"


def test_every_relative_link_of_the_readme_and_the_manual_resolves():
    assert broken_links([ROOT / "README.md", *_pages()]) == []


def test_the_readme_is_a_short_front_door_that_links_to_the_manual():
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    assert len(text.splitlines()) <= README_MAX_LINES
    for needle in ("make demo", "make test", "docs/demo_frame_08s.png"):
        assert needle in text
    linked = {t.partition("#")[0] for t in _relative_links(ROOT / "README.md")}
    assert {"docs/install.md", "docs/running.md", "docs/configuration.md"} <= linked


def test_the_configuration_reference_lives_on_its_docs_page_only():
    from experiments.reference import BEGIN

    assert BEGIN in (DOCS / "configuration.md").read_text(encoding="utf-8")
    assert BEGIN not in (ROOT / "README.md").read_text(encoding="utf-8")


def test_the_site_builds_in_strict_mode(tmp_path):
    pytest.importorskip("mkdocs", reason="mkdocs-material is not installed (not in the lock yet)")
    pytest.importorskip("material", reason="mkdocs-material is not installed (not in the lock yet)")
    done = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "-d", str(tmp_path / "site")],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert done.returncode == 0, done.stderr[-4000:]
    assert (tmp_path / "site" / "index.html").is_file()
    assert (tmp_path / "site" / "configuration" / "index.html").is_file()
