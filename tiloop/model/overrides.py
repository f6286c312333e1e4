"""Changes of a scene from the command line: ``--set SECTION.KEY=VALUE``.

``VALUE`` is read as a TOML value (``3``, ``1.9``, ``true``, ``"rpy"``, ``inf``); what does not
read as one is taken as a string, so ``--set hydrodynamics.model=rpy`` works unquoted. An empty
value removes the key (``--set hydrodynamics.order=`` when switching to a model without one).
The changed scene is validated by the scene's own schema (:func:`tiloop.model.scene.parse`), so
an unknown or misplaced key gives the usual :class:`~tiloop.model.schema.SceneError` naming it,
with the closest valid key.
"""

from __future__ import annotations

import copy
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from tiloop.model import scene as scenes
from tiloop.model.schema import SceneError, dumps, tomllib, unknown_key


def parse_assignment(text: str) -> tuple[str, str, Any]:
    """Split ``SECTION.KEY=VALUE`` into section, key and value.

    Parameters
    ----------
    text : str
        ``fibre.B=15000``, ``hydrodynamics.lubrication_range=1.9``; ``title=x`` for a
        top-level key (section ``""``). An empty value means: remove the key.

    Returns
    -------
    (str, str, Any)
        Section (``""`` for the top level), key, and the value (None: remove the key).

    Raises
    ------
    SceneError
        When ``text`` has no ``=`` or no key.

    Examples
    --------
    >>> parse_assignment("hydrodynamics.order=3")
    ('hydrodynamics', 'order', 3)
    >>> parse_assignment("hydrodynamics.model=rpy")
    ('hydrodynamics', 'model', 'rpy')
    """
    name, sep, raw = text.partition("=")
    name = name.strip()
    if not sep or not name:
        raise SceneError(f"--set {text!r}: must be SECTION.KEY=VALUE (e.g. fibre.B=15000)")
    section, dot, key = name.rpartition(".")
    if not key or (dot and not section):
        raise SceneError(f"--set {text!r}: must be SECTION.KEY=VALUE (e.g. fibre.B=15000)")
    raw = raw.strip()
    if not raw:
        return section, key, None
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw
    return section, key, value


def apply(data: dict[str, Any], assignments: Iterable[str]) -> dict[str, Any]:
    """A copy of the scene table ``data`` (as tomllib reads it) with the assignments made.

    Parameters
    ----------
    data : dict
    assignments : iterable of str
        ``SECTION.KEY=VALUE`` each (:func:`parse_assignment`).

    Raises
    ------
    SceneError
        For a malformed assignment, or a section that is not a table of the scene.
    """
    out = copy.deepcopy(data)
    sections = [name for name in scenes.SCHEMA if name]
    for text in assignments:
        section, key, value = parse_assignment(text)
        if section:
            if section not in sections:
                raise unknown_key("", section, sections)
            table = out.setdefault(section, {})
            if not isinstance(table, dict):
                raise SceneError(f"{section}: must be a table [{section}]")
        else:
            table = out
        if value is None:
            table.pop(key, None)
        else:
            table[key] = value
    return out


def loads(text: str, assignments: Iterable[str] = (), source: Path | None = None) -> scenes.Scene:
    """Validate the scene ``text`` with ``assignments`` applied.

    Parameters
    ----------
    text : str
        Scene TOML.
    assignments : iterable of str
        ``SECTION.KEY=VALUE`` each.
    source : Path, optional
        The scene's path (for relative ``initial.file``).

    Raises
    ------
    SceneError
        For bad TOML, a bad assignment, or a changed scene that does not validate (the error
        names the key).

    Examples
    --------
    >>> text = '[fibre]\\nbeads = 8\\nB = 100\\n[run]\\nt_end = 1\\n'
    >>> loads(text, ["fibre.B=200"]).fibre.B
    200.0
    """
    assignments = list(assignments)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        where = f"{source}: " if source else ""
        raise SceneError(f"{where}not valid TOML ({exc})") from None
    if not assignments:
        return scenes.parse(data, text=text, source=source)
    changed = apply(data, assignments)
    note = "".join(f"# --set {a}\n" for a in assignments)
    return scenes.parse(changed, text=note + dumps(changed), source=source)


def write_changed(scene_path: str | Path, assignments: Iterable[str], target: str | Path) -> Path:
    """Write the scene file ``scene_path`` with the assignments applied to ``target``.

    A relative ``initial.file`` is made absolute (it was relative to the original's folder),
    so the written scene runs from anywhere. The changed scene is validated first.

    Parameters
    ----------
    scene_path : path-like
    assignments : iterable of str
        ``SECTION.KEY=VALUE`` each.
    target : path-like
        Where to write the changed scene TOML.

    Returns
    -------
    Path
        ``target``.

    Raises
    ------
    SceneError
        For a missing or bad scene file, or a bad assignment (naming the key).
    """
    assignments = list(assignments)
    original = scenes.load(scene_path)
    changed = loads(original.text, assignments, source=original.source)
    data = apply(tomllib.loads(original.text), assignments)
    if changed.initial.file is not None:
        data.setdefault("initial", {})["file"] = str(changed.initial.file)
    target = Path(target)
    header = f"# {scene_path} with --set {' '.join(assignments)}\n"
    target.write_text(header + dumps(data))
    return target
