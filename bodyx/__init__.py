"""bodyx's shared core: what the generator (`generate`) and the evaluator (`bodyx_eval`)
both rely on, kept free of third-party dependencies so either side can import it."""
