"""Sub-commands of `bodyx-eval` (see `bodyx_eval.cli`)."""
