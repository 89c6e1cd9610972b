"""The front door: a README a newcomer reads in five minutes, whose links all resolve, and a documentation site
(mkdocs.yml, docs/) that builds with ``mkdocs build --strict``, so a broken link or a missing page fails."""

import os
import re
import subprocess
import sys
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
DOCS = ROOT / "docs"
#: markdown links and images, and the src/href of inline HTML
LINK = re.compile(r"!?\[[^\]]*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)|(?:src|href)=\"([^\"]+)\"")


def relative_links(text: str) -> list[str]:
    """The targets of a page's links that point into the repository (not a URL, not an anchor on the same page)."""
    text = re.sub(r"```.*?```", "", text, flags=re.S)  # code blocks hold no links
    targets = [a or b for a, b in LINK.findall(text)]
    return [t for t in targets if not re.match(r"^([a-z][a-z0-9+.-]*:|#)", t)]


def tracked(path: Path) -> bool:
    """In git's index (so a fresh clone has it), or simply present where this is no git checkout."""
    if not (ROOT / ".git").exists():
        return path.is_file()
    done = subprocess.run(["git", "ls-files", "--error-unmatch", str(path.relative_to(ROOT))], cwd=ROOT,
                          capture_output=True)
    return done.returncode == 0


def test_the_readme_is_short_and_every_relative_link_resolves_to_a_file_in_the_repo():
    text = README.read_text()
    assert len(text.splitlines()) <= 150, f"README.md has {len(text.splitlines())} lines; the docs take the rest"
    links = relative_links(text)
    assert "docs/assets/quickstart.png" in links  # the picture make demo makes, committed
    assert any(link.startswith("docs/") and link.endswith(".md") for link in links)  # where to go next
    for link in links:
        path = (ROOT / link.split("#")[0]).resolve()
        assert path.is_relative_to(ROOT) and path.is_file(), f"README link {link!r}: no such file in the repository"
        assert tracked(path), f"README link {link!r}: {path.relative_to(ROOT)} is not committed"


def test_the_readme_has_no_hand_typed_test_counts_or_dated_timings():
    """They go stale (issue 34): the docs' results pages carry them, each with its date and command."""
    text = README.read_text()
    assert not re.findall(r"\b\d+ (?:tests|passed)\b", text)
    assert not re.findall(r"\b20\d\d-\d\d-\d\d\b", text)


def _nav_files(nav) -> list[str]:
    if isinstance(nav, str):
        return [nav]
    if isinstance(nav, dict):
        return [f for value in nav.values() for f in _nav_files(value)]
    return [f for item in nav for f in _nav_files(item)]


def test_every_docs_page_is_in_the_nav_and_its_links_resolve():
    """What --strict checks, in a second instead of a build: each page is reachable, and each relative link
    (to a page, a picture) names a file of the site."""
    nav = _nav_files(yaml.safe_load((ROOT / "mkdocs.yml").read_text())["nav"])
    pages = sorted(str(p.relative_to(DOCS)) for p in DOCS.rglob("*.md"))
    assert sorted(nav) == pages
    for page in pages:
        for link in relative_links((DOCS / page).read_text()):
            target = ((DOCS / page).parent / link.split("#")[0]).resolve()
            assert target.is_relative_to(DOCS) and target.is_file(), f"docs/{page}: link {link!r} names no file in docs/"


def test_the_docs_build_with_strict(tmp_path):
    """About 10 s on a quiet 2-core machine (make docs), so it runs in make test-fast too."""
    site = tmp_path / "site"
    proc = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(site)], cwd=ROOT,
                          capture_output=True, text=True, timeout=900, env={**os.environ, "NO_MKDOCS_2_WARNING": "1"})
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-6000:]
    assert "WARNING" not in proc.stderr, proc.stderr[-6000:]
    config = (site / "reference/config/index.html").read_text()
    assert "dataset.schema.features" in config and "kind: online_eval" in config  # the generated reference
    api = (site / "reference/api/ope/index.html").read_text()
    assert "fit_fqe" in api  # from the docstrings (mkdocstrings)
    assert (site / "assets/quickstart.png").is_file() and (site / "assets/experiment_runs.png").is_file()
