"""Sweep state files: one run's last frame, B, time and scene, as JSON small enough to commit.

The campaign layer writes them (:func:`tiloop.campaign.chain.write_state`); what reads them
(the run chains, the stability tool) reads them here.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

STATE_FORMAT = "tiloop sweep state 1"
"""``format`` of a sweep state file."""


def load_state(path: str | os.PathLike) -> dict[str, Any]:
    """Read a state file.

    Returns
    -------
    dict
        ``format``, ``name``, ``B``, ``t`` [tau_b], ``t_end``, ``status``, ``positions``
        (N lists of 3 [d]) and, where written, ``scene`` (its TOML text).

    Raises
    ------
    ValueError
        If it is missing or not a state file.
    """
    try:
        state = json.loads(Path(path).read_text())
    except (OSError, ValueError) as exc:
        raise ValueError(f"{path}: not a readable state file ({exc})") from None
    if not isinstance(state, dict) or state.get("format") != STATE_FORMAT:
        raise ValueError(f"{path}: not a tiloop sweep state file")
    return state
