"""bodyx-sweep: map where each claim holds, over generator and evaluator axes, on Dask."""
