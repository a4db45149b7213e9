"""On-disk formats for episode shards, by name (`--format parquet,mcap`)."""
from __future__ import annotations

from bodyx.registry import Registry
from generate.writers import parquet  # noqa: F401  (registers itself)
from generate.writers.base import WRITERS, ShardWriter


def writers() -> Registry[type[ShardWriter]]:
    """Every shard writer, plugins' included; MCAP is imported here, on first use, not
    with the package (its dependencies are heavier)."""
    from generate.writers import mcap  # noqa: F401  (registers itself)

    return WRITERS
