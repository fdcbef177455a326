"""Running the per-image and per-pair stages on a Dask cluster (``dask.distributed``), imported lazily: the engine
(``engine``) that the feature stages hand their tasks to when one is given instead of the in-process pool."""

from raybundle.cluster.engine import ClusterOptions, DaskEngine, open_engine

__all__ = ["ClusterOptions", "DaskEngine", "open_engine"]
