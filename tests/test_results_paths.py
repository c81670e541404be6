"""results/README.md is the index of the results: every file, folder and link it names exists, and every
in-page link lands on a heading (issue 21). No code lives under results/."""

from __future__ import annotations

import itertools
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "results"
INDEX = RESULTS / "README.md"
TOP = ("results", "bench", "forceopt", "tests", "learn", "docs", "notebooks")


def expand(pattern: str) -> list[str]:
    """Shell brace expansion of one path: ``a_{x,y}{,_z}.json`` → four names."""
    parts = re.split(r"(\{[^{}]*\})", pattern)
    options = [p[1:-1].split(",") if p.startswith("{") else [p] for p in parts]
    return ["".join(c) for c in itertools.product(*options)]


def named_paths(text: str) -> set[str]:
    """Repository paths the text names: links, ``top/…`` paths and bare results file names in backticks."""
    found = set()
    for target in re.findall(r"\]\(([^)\s]+)\)", text):
        if not re.match(r"[a-z]+:|#", target):
            found.add(str((RESULTS / target.split("#")[0]).relative_to(ROOT)))
    text = re.sub(r"\[[^\]]*\]\([^)]*\)", " ", text)  # a link's text is checked through its target
    for path in re.findall(rf"(?<![\w./-])((?:{'|'.join(TOP)})/[\w./{{}},-]*)", text):
        path = path.split("::")[0].rstrip(".,")
        if "<" not in path and "*" not in path and not path.endswith("/..."):
            found.update(expand(path))
    for name in re.findall(r"`([\w{},.-]+\.(?:jsonl|json|md))`", text):
        found.update(f"results/{n}" for n in expand(name))  # a bare name is one of results/
    return found


def slug(heading: str) -> str:
    """GitHub's anchor of a heading."""
    text = re.sub(r"[`*]", "", heading).strip().lower()
    return re.sub(r"[^\w\- ]", "", text).replace(" ", "-")


def test_every_path_the_index_names_exists():
    text = INDEX.read_text()
    paths = named_paths(text)
    assert len(paths) > 30, paths  # the index names its files
    missing = sorted(p for p in paths if not (ROOT / p).exists())
    assert not missing, missing


def test_every_in_page_link_lands_on_a_heading():
    text = INDEX.read_text()
    prose = re.sub(r"^```.*?^```", "", text, flags=re.M | re.S)  # a comment in a code block is no heading
    anchors = {slug(h) for h in re.findall(r"^#+ (.+)$", prose, flags=re.M)}
    links = re.findall(r"\]\(#([^)]+)\)", text)
    assert links
    assert not sorted(set(links) - anchors), sorted(set(links) - anchors)


@pytest.mark.parametrize("suffix", [".py", ".ipynb", ".sh"])
def test_no_code_under_results(suffix):
    assert not sorted(RESULTS.rglob(f"*{suffix}"))
