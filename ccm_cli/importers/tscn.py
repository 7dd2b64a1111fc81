"""A reader for Godot 4's text scene format (``.tscn``): sections
(``[gd_scene]``, ``[sub_resource]``, ``[node]``, ...) with their header
attributes and ``key = value`` properties, values parsed into Python: numbers,
strings, arrays, dictionaries and constructors such as ``Vector2(1, 2)`` or
``PackedFloat32Array(...)`` as `Ctor`."""

from __future__ import annotations

import re
from dataclasses import dataclass, field

from ccm_cli.errors import InputError
from ccm_cli.importers.source import MAX_NESTING, too_deep

_NUMBER = re.compile(r"[-+]?(?:\d+\.?\d*(?:[eE][-+]?\d+)?|\.\d+(?:[eE][-+]?\d+)?)")
_IDENT = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
_KEY = re.compile(r"[^\s=\[][^\s=]*")


@dataclass(frozen=True)
class Ctor:
    """A constructor value, ``Name(args...)``."""

    name: str
    args: tuple


@dataclass
class Section:
    """One ``[tag attr=value ...]`` section and its properties, in file order."""

    tag: str
    attrs: dict
    props: dict = field(default_factory=dict)
    line: int = 0


class _Parser:
    def __init__(self, text: str, file: str):
        self.s, self.i, self.file = text, 0, file
        self.depth = 0  # arrays, dictionaries and constructors open around self.i

    def error(self, msg: str):
        line = self.s.count("\n", 0, self.i) + 1
        raise InputError(f"line {line}: {msg}", file=self.file)

    def ws(self):
        s, n = self.s, len(self.s)
        while self.i < n:
            c = s[self.i]
            if c in " \t\r\n":
                self.i += 1
            elif c == ";" and (self.i == 0 or s[self.i - 1] == "\n"):
                while self.i < n and s[self.i] != "\n":
                    self.i += 1
            else:
                break

    def string(self) -> str:
        s, i = self.s, self.i + 1
        out = []
        while i < len(s):
            c = s[i]
            if c == '"':
                self.i = i + 1
                return "".join(out)
            if c == "\\" and i + 1 < len(s):
                e = s[i + 1]
                if e == "u" and i + 5 < len(s):
                    out.append(chr(int(s[i + 2 : i + 6], 16)))
                    i += 6
                    continue
                out.append({"n": "\n", "t": "\t", "r": "\r"}.get(e, e))
                i += 2
                continue
            out.append(c)
            i += 1
        self.error("unterminated string")

    def value(self):
        self.ws()
        s = self.s
        if self.i >= len(s):
            self.error("expected a value, found the end of the file")
        c = s[self.i]
        if c == '"':
            return self.string()
        if c in "&^" and s.startswith('"', self.i + 1):
            self.i += 1
            return self.string()
        if c == "[":
            return self.items("]")
        if c == "{":
            self.enter()
            self.i += 1
            out = {}
            while True:
                self.ws()
                if s.startswith("}", self.i):
                    self.i += 1
                    self.depth -= 1
                    return out
                k = self.value()
                self.ws()
                if not s.startswith(":", self.i):
                    self.error("expected ':' in a dictionary")
                self.i += 1
                out[k if not isinstance(k, list) else tuple(k)] = self.value()
                self.ws()
                if s.startswith(",", self.i):
                    self.i += 1
        m = _NUMBER.match(s, self.i)
        if m:
            self.i = m.end()
            text = m.group()
            return float(text) if any(ch in text for ch in ".eE") else int(text)
        m = _IDENT.match(s, self.i)
        if m:
            self.i = m.end()
            word = m.group()
            if word in ("true", "false"):
                return word == "true"
            if word == "null":
                return None
            if word in ("inf", "inf_neg", "nan"):
                return {"inf": float("inf"), "inf_neg": float("-inf"), "nan": float("nan")}[word]
            self.ws()
            if s.startswith("[", self.i):  # typed container: Array[int]([...])
                depth = 0
                while self.i < len(s):
                    depth += {"[": 1, "]": -1}.get(s[self.i], 0)
                    self.i += 1
                    if depth == 0:
                        break
                self.ws()
            if s.startswith("(", self.i):
                return Ctor(word, tuple(self.items(")")))
            self.error(f"unexpected word {word!r}")
        self.error(f"unexpected character {c!r}")

    def enter(self) -> None:
        """One level deeper; refused past `MAX_NESTING` (the parser recurses)."""
        self.depth += 1
        if self.depth > MAX_NESTING:
            self.error(too_deep("values"))

    def items(self, close: str) -> list:
        self.enter()
        self.i += 1
        out = []
        while True:
            self.ws()
            if self.s.startswith(close, self.i):
                self.i += 1
                self.depth -= 1
                return out
            out.append(self.value())
            self.ws()
            if self.s.startswith(",", self.i):
                self.i += 1
            elif not self.s.startswith(close, self.i):
                self.error(f"expected ',' or {close!r}")

    def sections(self) -> list[Section]:
        out: list[Section] = []
        s = self.s
        while True:
            self.ws()
            if self.i >= len(s):
                return out
            if s[self.i] == "[":
                line = s.count("\n", 0, self.i) + 1
                self.i += 1
                m = _IDENT.match(s, self.i)
                if not m:
                    self.error("expected a section name")
                self.i = m.end()
                tag = m.group()
                attrs = {}
                while True:
                    self.ws()
                    if s.startswith("]", self.i):
                        self.i += 1
                        break
                    m = _IDENT.match(s, self.i)
                    if not m:
                        self.error("expected an attribute")
                    self.i = m.end()
                    self.ws()
                    if not s.startswith("=", self.i):
                        self.error("expected '=' after an attribute")
                    self.i += 1
                    attrs[m.group()] = self.value()
                out.append(Section(tag, attrs, line=line))
                continue
            m = _KEY.match(s, self.i)
            if not m or not out:
                self.error("expected a property or a section")
            self.i = m.end()
            self.ws()
            if not s.startswith("=", self.i):
                self.error("expected '=' after a property name")
            self.i += 1
            out[-1].props[m.group()] = self.value()


def parse(text: str, *, file: str) -> list[Section]:
    """The sections of a ``.tscn`` text."""
    if not text.lstrip("\ufeff \t\r\n").startswith("[gd_scene"):
        raise InputError("not a Godot text scene (no [gd_scene] header)", file=file)
    return _Parser(text, file).sections()
