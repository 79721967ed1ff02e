"""Screening stages (thesis ch. 4): each a pure function from a design table to a table with
``passed``, ``reason`` and its metrics. Files are read and written in :mod:`splitsearch.report`."""

STAGES = ("rank",)
