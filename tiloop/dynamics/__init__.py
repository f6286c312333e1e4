"""Steady states, periodic orbits and their stability, in the frame of the loop.

Layer 4 (imports :mod:`tiloop.model`, :mod:`tiloop.io`, :mod:`tiloop.analysis`).
"""
