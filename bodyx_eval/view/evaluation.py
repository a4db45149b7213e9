"""TEMPORARY (being written): evaluation results."""
from __future__ import annotations
class Report:
    def views(self): return []
def load_report(path, dataset): raise NotImplementedError
def log_report(rec, report): raise NotImplementedError
