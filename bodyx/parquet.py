"""The contract's Parquet columns as an Arrow schema, for the writer and the reader alike.

Kept apart from `bodyx.contract` because it needs pyarrow, which the contract must not.
"""
from __future__ import annotations

import pyarrow as pa

from bodyx.contract import COLUMNS, JOINTS_LENGTH, PARQUET_SCHEMA_METADATA_KEY


def arrow_schema(n_joints: int, schema_version: str | None = None) -> pa.Schema:
    """The columns and types of a shard for a robot with `n_joints` joints, in contract
    order; with `schema_version`, also the metadata that a shard carries."""
    fields = []
    for col in COLUMNS:
        scalar = pa.type_for_alias(col.dtype)
        if col.length is not None:
            scalar = pa.list_(scalar, n_joints if col.length == JOINTS_LENGTH else int(col.length))
        fields.append((col.name, scalar))
    metadata = None if schema_version is None else {PARQUET_SCHEMA_METADATA_KEY: schema_version}
    return pa.schema(fields, metadata=metadata)
