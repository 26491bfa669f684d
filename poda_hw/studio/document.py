"""The figure being edited in the studio: its TOML file held as a `tomlkit` document (comments, order
and layout kept), each edit tried on a copy and loaded by the figure's own loader — `poda check`'s.

    doc = FigureDocument.load("my_quadruped.toml")
    doc = doc.edit(("dynamics", "mass_kg"), 2.0)                        # a new document, validated
    doc = doc.edit(("chain", "front_left", "reference_from_hip_m"), [0.0, 0.03, -0.13])
    doc = doc.edit(("gaits", "walk", "phase", "front_left"), 0.25)
    doc.figure, doc.text                  # the Figure of the text now, and the text
    doc.save()                            # the file replaced atomically, the old one kept as FILE.bak

A key is a path of names from the top of the file: tables by name, a `[[chain]]` or `[[section]]` by
its `name` (or its index); a table on the way that the file lacks is added (`[dynamics]`, a
`[gaits.NAME]`); the value None removes the key. An edit the loader refuses raises PodaError, one
line naming the file, line and key (its first problem), and the document it was tried on is left as it
was (documents are never changed in place).
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import tomlkit
from tomlkit.exceptions import TOMLKitError

from ..config.schema import Source, read_config_text
from ..config.tomledit import trailing
from ..errors import ConfigError, PodaError
from ..figure.loader import figure_from_source
from ..figure.model import Figure
from ..files import write_with_backup

#: a key: table names, with a [[chain]] or [[section]] named by its `name` (str) or index (int)
Key = Sequence[str | int]
#: the arrays of tables whose entries a key names by their `name`
NAMED_ARRAYS = ("chain", "section")


def one_line(e: PodaError) -> str:
    """The first problem of a refusal (the loader lists them all; the page shows one line)."""
    if isinstance(e, ConfigError) and e.problems:
        more = len(e.problems) - 1
        return str(e.problems[0]) + (f" (and {more} more)" if more else "")
    return str(e).splitlines()[0] if str(e) else type(e).__name__


class FigureDocument:
    """The figure file `path` as the document `doc` (tomlkit) and its validated `figure`. Build it with
    `load`; `edit` gives a new one."""

    def __init__(self, path: Path, doc: tomlkit.TOMLDocument, figure: Figure):
        self.path, self.doc, self.figure = path, doc, figure

    @classmethod
    def load(cls, path: str | Path) -> FigureDocument:
        """The figure file at `path`, loaded and validated; PodaError (one line) when it does not."""
        path = Path(path)
        try:
            text = read_config_text(path)
        except ConfigError as e:
            raise PodaError(one_line(e)) from None
        return cls(path, _parse(text, path), _figure(text, path))

    @property
    def text(self) -> str:
        return tomlkit.dumps(self.doc)

    def get(self, key: Key, default: Any = None) -> Any:
        """The value at `key` (plain Python: numbers, strings, lists, dicts), or `default`."""
        node: Any = self.doc
        for part in key:
            node = _child(node, part, create=False)
            if node is None:
                return default
        return node.unwrap() if hasattr(node, "unwrap") else node

    def edit(self, key: Key, value: Any) -> FigureDocument:
        """A new document with `key` set to `value` (None: removed), validated by the figure loader;
        PodaError (one line: file, line, key) when refused — this document unchanged."""
        return self.edits([(key, value)])

    def edits(self, changes: Sequence[tuple[Key, Any]]) -> FigureDocument:
        """A new document with every (key, value) of `changes` set, validated as a whole (see `edit`)."""
        doc = copy.deepcopy(self.doc)
        for key, value in changes:
            _set(doc, tuple(key), value)
        text = tomlkit.dumps(doc)
        return FigureDocument(self.path, _parse(text, self.path), _figure(text, self.path))

    def save(self) -> Path:
        """Write the document to its file atomically, the previous file kept as FILE.bak
        (`files.write_with_backup`); the path written."""
        return write_with_backup(self.path, self.text, "figure file")


def _parse(text: str, path: Path) -> tomlkit.TOMLDocument:
    try:
        return tomlkit.parse(text)
    except TOMLKitError as e:
        raise PodaError(f"{path}: not valid TOML: {e}") from None


def _figure(text: str, path: Path) -> Figure:
    """The figure of `text` by the loader `poda check` uses; PodaError, one line, when refused."""
    try:
        return figure_from_source(Source.parse(text, str(path)))
    except PodaError as e:
        raise PodaError(one_line(e)) from None


def _child(node: Any, part: str | int, create: bool) -> Any:
    """`node`'s child `part` (a table's key; an array of tables' entry by index or `name`); a missing
    table added when `create`, else None."""
    if isinstance(node, tomlkit.items.AoT) or isinstance(node, list):
        entries = list(node)
        if isinstance(part, int):
            return entries[part] if -len(entries) <= part < len(entries) else None
        return next((t for t in entries if isinstance(t, dict) and t.get("name") == part), None)
    if not isinstance(node, dict) or not isinstance(part, str):
        return None
    if part not in node:
        if not create:
            return None
        node[part] = tomlkit.table() if part not in NAMED_ARRAYS else tomlkit.aot()
    return node[part]


def _set(doc: tomlkit.TOMLDocument, key: tuple, value: Any) -> None:
    """Set `key` of `doc` to `value` in place (None: removed); PodaError naming the key when it does
    not lead to a table."""
    if not key or not isinstance(key[-1], str):
        raise PodaError(f"cannot set {_name(key)}: a key ends in a name")
    node: Any = doc
    for i, part in enumerate(key[:-1]):
        nxt = _child(node, part, create=True)
        if nxt is None or not isinstance(nxt, dict | tomlkit.items.AoT):
            raise PodaError(f"{_name(key)}: {_name(key[:i + 1])} is not a table of the figure file")
        node = nxt
    if not isinstance(node, dict):
        raise PodaError(f"{_name(key)}: {_name(key[:-1])} is not a table of the figure file")
    if value is None:
        node.pop(key[-1], None)
    elif key[-1] in node or not isinstance(node, tomlkit.items.Table):
        node[key[-1]] = value
    else:                     # a new key goes before the comments that lead into the next table
        tail = trailing(node)
        node[key[-1]] = value
        node.value.body.extend(tail)


def _name(key: Sequence) -> str:
    """`key` as docs/config.md writes it: `chain.front_left.reference_from_hip_m`."""
    return ".".join(str(p) for p in key)
