"""rerun recordings of a dataset and of its evaluation (`bodyx-eval view`).

    from bodyx_eval.view import build_recording
    build_recording("datasets/paper-seed0", "paper-seed0.rrd", results="reports/paper")

Open the result with `rerun paper-seed0.rrd`.
"""
from bodyx_eval.view.recording import build_recording

__all__ = ["build_recording"]
