"""The README is a front page: short, every link resolves, and the accounts it used to
hold stand on the documentation pages with their numbers."""
import re
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"
#: The last README that held the results accounts; every number it states (with the word
#: after it) stands in README.md or on a page under docs/.
ACCOUNTS_COMMIT = "df9b339"
LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)\)")
NUMBER = re.compile(r"(?<![\w.])(-?\d+(?:[.,]\d+)*(?:e-?\d+)?)\s*([A-Za-z%^/]+)?")


def _slug(heading):
    """The anchor GitHub and mkdocs' toc give a heading."""
    text = re.sub(r"[^\w\- ]", "", heading.strip().lower())
    return text.replace(" ", "-")


def _anchors(md_file):
    return {_slug(line.lstrip("#")) for line in md_file.read_text().splitlines()
            if re.match(r"^#{1,6} ", line)}


def _numbers(text):
    text = re.sub(r"\s+", " ", text)
    return {(m.group(1), m.group(2) or "") for m in NUMBER.finditer(text)}


def test_the_readme_is_a_front_page():
    assert len(README.read_text().splitlines()) <= 300


def unresolved(page):
    """The links of ``page`` to a file that does not exist or a heading it lacks."""
    bad = []
    for target in (m.group(1) for m in LINK.finditer(page.read_text())):
        if re.match(r"^[a-z]+://", target) or target.startswith("mailto:"):
            continue
        path, _, anchor = target.partition("#")
        dest = (page.parent / path).resolve() if path else page
        if not dest.exists() or (anchor and dest.suffix == ".md"
                                 and anchor not in _anchors(dest)):
            bad.append(target)
    return bad


@pytest.mark.parametrize("page", [README, *sorted((ROOT / "docs").rglob("*.md"))],
                         ids=lambda p: str(p.relative_to(ROOT)))
def test_every_link_resolves(page):
    assert not unresolved(page), f"{page.relative_to(ROOT)}: {unresolved(page)}"


def test_a_broken_link_is_found(tmp_path):
    (tmp_path / "other.md").write_text("## The remedy: variances pooled by experience\n")
    page = tmp_path / "p.md"
    page.write_text("# Top\n[a](missing.md) [b](#nowhere) [c](#top) "
                    "[d](other.md#the-remedy-variances-pooled-by-experience) [e](other.md#x) "
                    "[f](https://example.org/missing)\n")
    assert unresolved(page) == ["missing.md", "#nowhere", "other.md#x"]


def test_every_number_of_the_old_readme_stands_on_a_page():
    git = shutil.which("git")
    old = subprocess.run([git, "show", f"{ACCOUNTS_COMMIT}:README.md"], cwd=ROOT,
                         capture_output=True, text=True) if git else None
    if old is None or old.returncode != 0:
        pytest.skip(f"the repository's history (commit {ACCOUNTS_COMMIT}) is not here")
    now = README.read_text() + "".join(p.read_text() for p in (ROOT / "docs").rglob("*.md"))
    lost = sorted(_numbers(old.stdout) - _numbers(now))
    assert len(_numbers(old.stdout)) > 1000 and not lost, lost
