"""The numbers the README quotes from the reference report are in the file it cites for them.

Scope (a heuristic, on purpose narrow enough to be exact where it looks):
- the README's prose about `reports/paper/`: from "## What the reference report shows"
  up to "### Sensitivity to the posture-cell size", and the section "### The dense body
  image (`reports/paper/dense/`"; generated blocks (`<!-- generated: ... -->`, checked by
  tests/test_readme_tables.py) are left out;
- per paragraph (text between blank lines; a table is one paragraph), the files it cites:
  every backticked report file name in it (`ablation.md`, `claims.md`, `ablation.csv`,
  `dense.md`, `dense.csv`, `body3d.csv`), or when it cites none, the section's own
  citation (`claims.md` or `ablation.md` for the reference report, as its first paragraph
  says; `dense.md` for the dense section). A paragraph naming another report directory
  (`reports/large-room/`, ...) is about that report and is skipped;
- every decimal number it quotes (`0.94`, `−0.17`, `50.6`), except lengths and angles
  of the scene's config (followed by m, px, rad or °): some number in one of the cited
  files has to round to it at the README's precision, and an interval `m [lo, hi]` has
  to be an interval of one of them, all three rounding to the README's. Integers (counts,
  seeds) and numbers in other files are not checked.
It fails when a number is cited to a file that does not hold it (a value only in
ablation.csv quoted as from ablation.md), or when the report is regenerated and a
quoted number changes. A rounding to fewer digits passes, a retyped digit does not.
"""
from __future__ import annotations

import re
from decimal import ROUND_HALF_UP, Decimal

import pytest

from conftest import ROOT

README = ROOT / "README.md"
REPORT = ROOT / "reports" / "paper"
FILES = {"ablation.md": REPORT / "ablation.md", "claims.md": REPORT / "claims.md",
         "ablation.csv": REPORT / "ablation.csv", "dense.md": REPORT / "dense" / "dense.md",
         "dense.csv": REPORT / "dense" / "dense.csv", "body3d.csv": REPORT / "dense" / "body3d.csv"}
SECTIONS = (  # (start heading, end heading, the section's own citation)
    ("## What the reference report shows", "### Sensitivity to the posture-cell size", ("claims.md", "ablation.md")),
    ("### The dense body image (`reports/paper/dense/`", "## Where each claim holds", ("dense.md",)),
)
NUM = r"[−-]?\d+\.\d+"
INTERVAL = re.compile(rf"({NUM}) \[({NUM}), ({NUM})\]")
NUMBER = re.compile(rf"(?<![\w.\d−-])({NUM})(?![\d.]*\s?(?:m\b|px\b|rad\b|°))")
OTHER_REPORT = re.compile(r"reports/(?!paper/)[\w-]+/")


def _value(text: str) -> float:
    return float(text.replace("−", "-"))


def _digits(text: str) -> int:
    return len(text.split(".")[1])


def _rounded(text: str, digits: int) -> str:
    """The printed number rounded half up, as a reader rounds 50.55 to 50.6."""
    value = Decimal(text.replace("−", "-")).quantize(Decimal(1).scaleb(-digits), rounding=ROUND_HALF_UP)
    return str(value + 0)   # + 0: −0.00 is 0.00


_cache: dict[str, tuple[dict[int, set[str]], dict[int, set[tuple[str, ...]]]]] = {}


def _numbers(name: str) -> tuple[dict[int, set[str]], dict[int, set[tuple[str, ...]]]]:
    """A cited file's numbers and intervals, each rounded to 1..4 digits (a number to no
    more digits than it has)."""
    if name not in _cache:
        text = FILES[name].read_text(encoding="utf-8")
        numbers, intervals = set(re.findall(NUM, text)), set(INTERVAL.findall(text))
        _cache[name] = ({d: {_rounded(n, d) for n in numbers if _digits(n) >= d} for d in range(1, 5)},
                        {d: {tuple(_rounded(n, d) for n in iv) for iv in intervals if _digits(iv[0]) >= d}
                         for d in range(1, 5)})
    return _cache[name]


def _has_number(number: str, cited: tuple[str, ...]) -> bool:
    d = _digits(number)
    return d <= 4 and any(_rounded(number, d) in _numbers(name)[0][d] for name in cited)


def _has_interval(interval: tuple[str, str, str], cited: tuple[str, ...]) -> bool:
    """An interval of a cited Markdown file; a CSV holds one as three columns, so there
    each of the three numbers has to be in it."""
    d = _digits(interval[0])
    key = tuple(_rounded(n, d) for n in interval)
    return any(key in _numbers(name)[1].get(d, set()) if name.endswith(".md")
               else all(_has_number(n, (name,)) for n in interval) for name in cited)


def paragraphs() -> list[tuple[str, tuple[str, ...]]]:
    """(paragraph, the files it cites) over the scope of the module docstring."""
    text = re.sub(r"<!-- generated: .*?<!-- end: [^>]*-->", "", README.read_text(encoding="utf-8"), flags=re.S)
    found = []
    for start, end, own in SECTIONS:
        section = text[text.index(start):text.index(end, text.index(start))]
        for para in section.split("\n\n")[1:]:
            if OTHER_REPORT.search(para):
                continue
            cited = tuple(name for name in FILES if f"`{name}`" in para or f"/{name}`" in para)
            found.append((para, cited or own))
    return found


def problems(para: str, cited: tuple[str, ...]) -> list[str]:
    """The quoted numbers and intervals of `para` that no cited file holds."""
    out = [f"{m} [{lo}, {hi}]" for m, lo, hi in INTERVAL.findall(para) if not _has_interval((m, lo, hi), cited)]
    return out + [n for n in NUMBER.findall(INTERVAL.sub("", para)) if not _has_number(n, cited)]


def test_the_scope_finds_the_prose_and_its_citations():
    found = paragraphs()
    assert len(found) > 15
    assert any("ablation.csv" in cited for _, cited in found)
    assert any(cited == ("dense.md",) for _, cited in found)


def test_a_number_missing_from_the_cited_file_is_found():
    para = "The forest reaches 0.89 [0.85, 0.92] and 0.123 (`dense.md`)."
    assert problems(para, ("dense.md",)) == ["0.89 [0.85, 0.92]", "0.123"]


@pytest.mark.parametrize("index", range(len(paragraphs())))
def test_quoted_numbers_are_in_the_cited_file(index):
    para, cited = paragraphs()[index]
    missing = problems(para, cited)
    assert not missing, (f"README numbers {missing} are not in {', '.join(cited)} (cite the file that has "
                         f"them, or add them to the report): {para[:160]!r}")
