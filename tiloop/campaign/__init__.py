"""Campaigns: sweeps over B, chains of runs with their state files, phase diagrams.

Layer 6 (imports the layers below).

- :mod:`~tiloop.campaign.sweep`: a sweep file to many runs, local or on Dask.
- :mod:`~tiloop.campaign.chain`: runs continued across sessions, their state files.
- :mod:`~tiloop.campaign.phase`: B -> mode tables, critical-B fits, study folders.
"""
