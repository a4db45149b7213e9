"""Which of a report's datasets is the one being viewed: by identity, not by folder name.

A report (`run.json`, `dense.json`) lists its datasets, each with its folder name and,
when the report was written by this version, its identity (bodyx_eval.identity). The
viewed dataset is the entry with the same shards, else the same generator config and
seed; only an entry that records no identity is matched by its name. A same-named entry
of another identity is not this dataset (another seed written to the same folder name).
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from bodyx_eval.dataset import Dataset
from bodyx_eval.errors import BodyxError
from bodyx_eval.identity import manifest_identity

HOW = {"shards": "same shards", "config": "same config and seed"}
BY_NAME = "same folder name; the report records no identity"


@dataclass(frozen=True)
class Match:
    """The report's entry for the viewed dataset and why it was chosen."""

    entry: dict[str, Any]
    how: str

    @property
    def name(self) -> str:
        return str(self.entry["name"])

    def line(self, results: Path) -> str:
        """One line for stderr: which rows of which report the recording shows."""
        return f"results: {results}, rows of '{self.name}' ({self.how})"


def match_entry(record: Path, entries: list[dict[str, Any]], dataset: Dataset) -> Match:
    """The entry of `entries` (a report record's "datasets") that is `dataset`; one line
    naming `record` and what it holds if none is."""
    mine = manifest_identity(dataset.manifest)
    known = [e for e in entries if isinstance(e.get("identity"), dict)]
    for key, how in HOW.items():
        hits = [e for e in known if e["identity"].get(key) == mine[key]]
        if hits:   # a copy and its original both listed: the one of the viewed folder's name
            return Match(next((e for e in hits if str(e.get("name")) == dataset.name), hits[0]), how)
    named = [e for e in entries if e not in known and str(e.get("name")) == dataset.name]
    if named:
        return Match(named[0], BY_NAME)
    names = sorted(str(e.get("name")) for e in entries)
    why = ("none has its shards or its config and seed" if len(known) == len(entries)
           else "none with its identity, nor one of its name that records none")
    raise BodyxError(f"{record}: no results for dataset '{dataset.name}' ({dataset.root}): the report holds "
                     f"{names}, {why}")


def record_match(record: Path, dataset: Dataset) -> Match:
    """`match_entry` over the "datasets" of the report record `record` (run.json, dense.json)."""
    try:
        entries = list(json.loads(record.read_text(encoding="utf-8"))["datasets"])
    except (OSError, json.JSONDecodeError, UnicodeDecodeError, KeyError, TypeError) as exc:
        raise BodyxError(f"{record}: not a bodyx report record ({type(exc).__name__}: {exc})") from None
    return match_entry(record, entries, dataset)
