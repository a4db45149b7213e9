"""On-disk formats for episode shards, by name (`--format parquet,mcap`)."""
from __future__ import annotations

from generate.writers.base import ShardWriter
from generate.writers.parquet import ParquetShardWriter


def writers() -> dict[str, type[ShardWriter]]:
    """Registry of shard writers; MCAP is imported lazily (its dependencies are heavier)."""
    from generate.writers.mcap import McapShardWriter

    return {"parquet": ParquetShardWriter, "mcap": McapShardWriter}
