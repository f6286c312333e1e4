"""What the study's scripts share: the table each one writes into this folder's README.md,
between its markers ``<!-- begin: written by NAME -->`` and ``<!-- end: written by NAME -->``."""

from __future__ import annotations

import csv
from pathlib import Path

HERE = Path(__file__).resolve().parent


def between(text: str, name: str, body: str) -> str:
    """``text`` with what lies between the markers of ``name`` replaced by ``body`` (unchanged
    where the markers are missing)."""
    begin, end = f"<!-- begin: written by {name} -->", f"<!-- end: written by {name} -->"
    if begin not in text or end not in text:
        return text
    head, rest = text.split(begin, 1)
    return head + begin + "\n" + body + end + rest.split(end, 1)[1]


def into_readme(bodies: dict[str, str]) -> None:
    """Each marker name's table written into README.md (the file left alone if unchanged)."""
    readme = HERE / "README.md"
    if not readme.is_file():
        return
    old = new = readme.read_text()
    for name, body in bodies.items():
        new = between(new, name, body)
    if new != old:
        readme.write_text(new)


def write_csv(path: Path, rows: list[dict], fieldnames: list[str] | None = None) -> None:
    """``rows`` as a CSV with a header (the first row's keys unless ``fieldnames``)."""
    with open(path, "w", newline="") as stream:
        writer = csv.DictWriter(stream, fieldnames=fieldnames or list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
