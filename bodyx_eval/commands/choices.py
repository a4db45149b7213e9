"""The names and defaults `bodyx-eval`'s parsers list, check and show, standard library
only: `--help` and a refused argument answer before the evaluator's own modules (OpenCV,
scikit-learn, SciPy, pandas, pydantic) load; a command's `run` loads those.

Each value is defined where the evaluator uses it (named beside it here) and copied here;
tests/test_startup.py keeps every copy equal to its source. Plugins: a kind with
installed entry points takes its names from its real registry, which loads them (so a
broken plugin is still the one error line before any work, as the registries make it);
with none installed, the built-in names below are the registry's.
"""
from __future__ import annotations

from importlib.metadata import entry_points

from bodyx.registry import GROUPS

PAPER_ATTRIBUTES = ("disparity", "luminance", "chroma", "edge")   # bodyx_eval.attributes
DEFAULT_ATTRIBUTES = (*PAPER_ATTRIBUTES, "match_failure", "disparity_bm", "disparity_sgbm")   # bodyx_eval.ablation
BUILTIN_ATTRIBUTES = ("chroma", "colour_histogram", "disparity", "disparity_bm", "disparity_sgbm", "edge",
                      "edge_tensor", "gradient_energy", "lbp", "luminance", "match_failure")   # sorted(ATTRIBUTES)
BUILTIN_CLASSIFIERS = ("paper", "gmm-map", "kmeans", "otsu", "hebbian", "chance", "forest-oracle",
                       "lda-oracle")   # bodyx_eval.classifiers.classifier_names(), table order
BUILTIN_READERS = ("mcap", "parquet")   # bodyx_eval.readers.reader_formats()
MATCHERS = ("sgbm", "bm", "sgbm-half", "bm-half")   # bodyx_eval.attributes.disparity
DENSE_CLASSIFIERS = ("paper", "gmm-map", "lda-oracle", "forest-oracle", "chance")   # bodyx_eval.dense.evaluate
DENSE_MATCHER = "sgbm-half"   # bodyx_eval.dense.evaluate
FAILURE_POLICIES = ("zero", "exclude", "random")   # bodyx_eval.variance
NORMALIZATIONS = ("minmax", "standardize", "rank")   # bodyx_eval.variance
DEFAULT_MIN_VALID = 5   # bodyx_eval.variance
DEFAULT_CENTRE = 8   # bodyx_eval.table_settings
DEFAULT_MIN_VISITS = 5   # bodyx_eval.table_settings


def _plugins_installed(kind: str) -> bool:
    return any(True for _ in entry_points(group=GROUPS[kind]))


def attribute_names() -> list[str]:
    """Every attribute name, sorted (plugins included)."""
    if not _plugins_installed("attribute"):
        return list(BUILTIN_ATTRIBUTES)
    from bodyx_eval.attributes import ATTRIBUTES
    return sorted(ATTRIBUTES)


def classifier_names() -> list[str]:
    """Every classifier name, in table order (plugins included)."""
    if not _plugins_installed("classifier"):
        return list(BUILTIN_CLASSIFIERS)
    from bodyx_eval.classifiers import classifier_names as names
    return names()


def reader_formats() -> list[str]:
    """Every shard format with a reader, sorted (plugins included)."""
    if not _plugins_installed("reader"):
        return list(BUILTIN_READERS)
    from bodyx_eval.readers import reader_formats as formats
    return formats()
