"""The study: a card of axes, its tasks on dask.distributed, its results and figures."""
