"""Experiments on tuned and fixed policies: the reproduction study, the paper's claims, the report
and sweeps of tuning runs."""
