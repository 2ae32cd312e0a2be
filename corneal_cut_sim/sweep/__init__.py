"""Sweeps: many independent model runs through one executor (this process, local processes or
a dask.distributed cluster); the calling process writes every output."""
