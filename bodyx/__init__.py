"""bodyx's shared core: what the generator (`generate`) and the evaluator (`bodyx_eval`)
both rely on, so that neither imports the other.

- `bodyx.contract`: the dataset contract (columns, types, MCAP topics, schema version);
  standard library only;
- `bodyx.parquet`: the contract as an Arrow schema;
- `bodyx.files`: atomic writes and checksums;
- `bodyx.lifecycle`: how pool workers die with their parent and leave Ctrl-C to it;
- `bodyx.schema`: the typed boundary of every input (manifest, generator config, sweep
  spec), pydantic models both halves read through;
- `bodyx.errors` and `bodyx.cli`: the one bad-input error, the three commands' exit-code
  map and their parse-time argument types.
"""
