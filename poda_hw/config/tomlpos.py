"""Line numbers for TOML key paths.

`tomllib` parses values but forgets where they were. `key_lines(text)` scans the same text once and
maps every key path it meets to the 1-based line of its key, so a validation message can say
``file:line: chains[2].joints[4].gain: ...``. Paths are tuples of str (keys) and int (array indices),
exactly as they index the dict that `tomllib.loads` returns.
"""

from __future__ import annotations

Path = tuple


def key_lines(text: str) -> dict[tuple, int]:
    """Map each key path (and each array element path) of a TOML document to its line."""
    return _Scanner(text).run()


class _Scanner:
    def __init__(self, text: str):
        self.s = text
        self.i = 0
        self.line = 1
        self.out: dict[tuple, int] = {}
        self.aot_latest: dict[tuple, int] = {}  # resolved array-of-tables path -> latest index

    # -- low-level ---------------------------------------------------------------------------
    def peek(self, k: int = 0) -> str:
        j = self.i + k
        return self.s[j] if j < len(self.s) else ""

    def adv(self, n: int = 1) -> None:
        for _ in range(n):
            if self.i < len(self.s):
                if self.s[self.i] == "\n":
                    self.line += 1
                self.i += 1

    def skip_ws(self, newlines: bool) -> None:
        while self.i < len(self.s):
            c = self.s[self.i]
            if c in " \t\r" or (newlines and c == "\n"):
                self.adv()
            elif c == "#":
                while self.i < len(self.s) and self.s[self.i] != "\n":
                    self.adv()
            else:
                break

    def string(self) -> str:
        """Consume a string token at the cursor; return its (roughly unescaped) text."""
        q = self.peek()
        if self.s.startswith(q * 3, self.i):
            self.adv(3)
            end = self.s.find(q * 3, self.i)
            end = len(self.s) if end < 0 else end
            while self.s.startswith(q, end + 3):  # up to two quotes may close the string
                end += 1
            text = self.s[self.i:end]
            self.adv(end + 3 - self.i)
            return text
        self.adv()
        buf = []
        while self.i < len(self.s) and self.s[self.i] not in (q, "\n"):
            if q == '"' and self.s[self.i] == "\\":
                self.adv()
            buf.append(self.s[self.i])
            self.adv()
        self.adv()
        return "".join(buf)

    def key(self) -> list[str]:
        parts = []
        while True:
            self.skip_ws(False)
            c = self.peek()
            if c in ('"', "'"):
                parts.append(self.string())
            else:
                j = self.i
                while self.i < len(self.s) and (self.s[self.i].isalnum() or self.s[self.i] in "_-"):
                    self.adv()
                parts.append(self.s[j:self.i])
            self.skip_ws(False)
            if self.peek() == ".":
                self.adv()
                continue
            return parts

    # -- values ------------------------------------------------------------------------------
    def value(self, path: tuple) -> None:
        self.skip_ws(False)
        c = self.peek()
        if c in ('"', "'"):
            self.string()
        elif c == "[":
            self.adv()
            idx = 0
            while True:
                self.skip_ws(True)
                if self.peek() in ("]", ""):
                    self.adv()
                    return
                self.out.setdefault(path + (idx,), self.line)
                self.value(path + (idx,))
                idx += 1
                self.skip_ws(True)
                if self.peek() == ",":
                    self.adv()
        elif c == "{":
            self.adv()
            while True:
                self.skip_ws(True)
                if self.peek() in ("}", ""):
                    self.adv()
                    return
                line = self.line
                k = tuple(self.key())
                self.out.setdefault(path + k, line)
                self.skip_ws(False)
                if self.peek() == "=":
                    self.adv()
                self.value(path + k)
                self.skip_ws(True)
                if self.peek() == ",":
                    self.adv()
        else:
            while self.i < len(self.s) and self.s[self.i] not in ",]}\n#":
                self.adv()

    # -- document ----------------------------------------------------------------------------
    def run(self) -> dict[tuple, int]:
        table: tuple = ()
        while True:
            self.skip_ws(True)
            if self.i >= len(self.s):
                return self.out
            line = self.line
            if self.peek() == "[":
                aot = self.peek(1) == "["
                self.adv(2 if aot else 1)
                name = tuple(self.key())
                self.adv(2 if aot else 1)
                base = self._resolve(name)
                if aot:
                    n = self.aot_latest.get(base, -1) + 1
                    self.aot_latest[base] = n
                    self.out.setdefault(base, line)
                    table = base + (n,)
                else:
                    table = base
                self.out.setdefault(table, line)
            else:
                k = tuple(self.key())
                self.out.setdefault(table + k, line)
                self.skip_ws(False)
                if self.peek() == "=":
                    self.adv()
                self.value(table + k)

    def _resolve(self, name: tuple) -> tuple:
        """Insert the latest element index after each parent of `name` that is an array of tables."""
        out: tuple = ()
        for k, part in enumerate(name):
            out = out + (part,)
            if k < len(name) - 1 and out in self.aot_latest:
                out = out + (self.aot_latest[out],)
        return out


def format_path(path: tuple) -> str:
    """('chains', 2, 'joints', 4, 'gain') -> 'chains[2].joints[4].gain'."""
    out = ""
    for p in path:
        if isinstance(p, int):
            out += f"[{p}]"
        else:
            out += ("." if out else "") + p
    return out or "(top level)"


def line_of(lines: dict[tuple, int], path: tuple) -> int | None:
    """Line of `path`, or of its deepest known parent."""
    path = tuple(path)
    while path:
        if path in lines:
            return lines[path]
        path = path[:-1]
    return None
