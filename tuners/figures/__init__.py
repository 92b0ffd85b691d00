"""Figures of runs and studies (``plots``) and the worker that draws them in a forked child while
the caller computes (``worker``)."""
