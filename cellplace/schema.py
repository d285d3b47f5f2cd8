"""Reading YAML input safely, with key paths and line numbers for every error.

``load_yaml(path)`` never executes YAML tags (safe loading). Mappings become
:class:`LineDict`, which remembers the line of each key, so that
:class:`Field` can say ``<file>:<line>: <key path>: <what is wrong>``.

Bounds (docs/reliability.md): a file is read only if it is a regular file of at
most :data:`MAX_YAML_BYTES`; a document is built only if its nesting is at most
:data:`MAX_YAML_DEPTH` deep and it has at most :data:`MAX_YAML_NODES` nodes with
every alias counted as a copy of its anchor ("billion laughs" documents are
refused after composing, before any Python object is built). Values echoed in
error messages are cut to :data:`MAX_ECHO` characters.
"""

from __future__ import annotations

import math
import os
import stat
from pathlib import Path

import yaml

from .errors import InputError

__all__ = [
    "LineDict",
    "Field",
    "parse_yaml",
    "load_yaml",
    "read_text_file",
    "show",
    "key_text",
    "MAX_YAML_BYTES",
    "MAX_YAML_DEPTH",
    "MAX_YAML_NODES",
    "MAX_ECHO",
]


class LineDict(dict):
    """A dict that knows the 1-based line of each of its keys (``.lines``) and of itself."""

    lines: dict
    line: int | None = None


#: the largest YAML file read (bytes): the pure-Python parser needs about 3 s and
#: 80 MB per MB of YAML, so 4 MiB is ~12 s and ~350 MB; a real cell file is < 100 kB
MAX_YAML_BYTES = 4 * 1024 * 1024
#: the deepest nesting of mappings and lists (a job needs 5)
MAX_YAML_DEPTH = 64
#: the most nodes of a document, each alias counted as a copy of its anchor
#: (a 4 MiB file written out holds about 500,000)
MAX_YAML_NODES = 1_000_000
#: the longest value echoed in an error message (characters)
MAX_ECHO = 60


def show(value, limit=MAX_ECHO):
    """``repr`` of a value for an error message, at most ``limit`` characters (then "…").

    Long lists are not formatted whole (a 10^6-entry list costs no more than a short one).
    """
    text = _short_repr(value, limit)
    return text if len(text) <= limit else text[:limit] + "…"


def _short_repr(value, limit):
    if isinstance(value, list):
        parts, size = [], 0
        for v in value:
            if size > limit:
                parts.append("…")
                break
            parts.append(_short_repr(v, limit))
            size += len(parts[-1]) + 2
        return "[" + ", ".join(parts) + "]"
    if isinstance(value, dict):
        return "{…}" if value else "{}"
    if isinstance(value, str):
        return repr(value[: limit + 1])
    if isinstance(value, int) and not isinstance(value, bool) and abs(value) > 10**limit:
        return f"{'-' if value < 0 else ''}an integer of {len(str(abs(value)))} digits"
    return repr(value)[: limit + 1]


def key_text(key, limit=MAX_ECHO):
    """A mapping key as shown in a key path, at most ``limit`` characters (then "…")."""
    text = str(key)
    return text if len(text) <= limit else text[:limit] + "…"


class _Loader(yaml.SafeLoader):
    """SafeLoader that refuses too deep nesting while composing and alias bombs before constructing."""

    _depth = 0

    def compose_node(self, parent, index):
        self._depth += 1
        try:
            if self._depth > MAX_YAML_DEPTH:
                mark = self.peek_event().start_mark
                raise InputError(None, "(YAML)", f"nested more than {MAX_YAML_DEPTH} levels deep", line=mark.line + 1)
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1

    def compose_document(self):
        node = super().compose_document()
        _check_expansion(node)
        return node


def _check_expansion(root):
    """Raise InputError if ``root`` expanded (aliases as copies) exceeds the node or depth bound.

    Memoised per node, so a billion-laughs document is measured in the time of its
    few distinct nodes; an alias to an enclosing node (a cycle) is refused too.
    """
    sizes = {}  # id(node) -> (expanded nodes, expanded depth)
    active = set()

    def visit(node, depth):
        key = id(node)
        if key in sizes:
            size, below = sizes[key]
            if depth + below - 1 > MAX_YAML_DEPTH:
                _too_deep(node)
            return size
        if key in active:
            raise InputError(
                None,
                "(YAML)",
                "an alias refers to a node that contains it; expected no cycles",
                line=node.start_mark.line + 1,
            )
        if depth > MAX_YAML_DEPTH:
            _too_deep(node)
        if isinstance(node, yaml.SequenceNode):
            children = node.value
        elif isinstance(node, yaml.MappingNode):
            children = [n for pair in node.value for n in pair]
        else:
            sizes[key] = (1, 1)
            return 1
        active.add(key)
        size, below = 1, 1
        for child in children:
            size += visit(child, depth + 1)
            below = max(below, 1 + sizes[id(child)][1])
            if size > MAX_YAML_NODES:
                raise InputError(
                    None,
                    "(YAML)",
                    f"more than {MAX_YAML_NODES:,} values once aliases are expanded; expected a smaller document"
                    " (an alias bomb?)",
                    line=node.start_mark.line + 1,
                )
        active.discard(key)
        sizes[key] = (size, below)
        return size

    if root is not None:
        visit(root, 1)


def _too_deep(node):
    raise InputError(
        None,
        "(YAML)",
        f"nested more than {MAX_YAML_DEPTH} levels deep (with aliases expanded)",
        line=node.start_mark.line + 1,
    )


def _construct_mapping(loader, node):
    loader.flatten_mapping(node)
    out = LineDict()
    out.lines = {}
    out.line = node.start_mark.line + 1
    for key_node, value_node in node.value:
        key = loader.construct_object(key_node, deep=True)
        if not isinstance(key, str | int | float | bool):
            raise InputError(
                None, key_text(key), "mapping keys must be plain strings", line=key_node.start_mark.line + 1
            )
        if key in out:
            raise InputError(None, key_text(key), "key given twice", line=key_node.start_mark.line + 1)
        out[key] = loader.construct_object(value_node, deep=True)
        out.lines[key] = key_node.start_mark.line + 1
    return out


_Loader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping)


def parse_yaml(text, file="<input>"):
    """Parse YAML text safely into plain data (mappings as :class:`LineDict`)."""
    try:
        return yaml.load(text, Loader=_Loader)  # noqa: S506 - _Loader is a SafeLoader
    except InputError as err:
        raise InputError(file, err.key, err.message, line=err.line) from None
    except yaml.MarkedYAMLError as err:
        mark = err.problem_mark or err.context_mark
        line = mark.line + 1 if mark is not None else None
        what = (err.problem or str(err)).strip()
        raise InputError(file, "(YAML syntax)", f"{_cut(what)}; expected valid YAML", line=line) from None
    except yaml.YAMLError as err:
        raise InputError(file, "(YAML syntax)", f"{_cut(str(err))}; expected valid YAML") from None
    except RecursionError:  # not reachable with MAX_YAML_DEPTH; kept so no traceback escapes
        raise InputError(file, "(YAML)", f"nested too deep; expected at most {MAX_YAML_DEPTH} levels") from None


def _cut(text, limit=2 * MAX_ECHO):
    text = " ".join(str(text).split())
    return text if len(text) <= limit else text[:limit] + "…"


def read_text_file(path, limit=MAX_YAML_BYTES):
    """The UTF-8 text of a regular file of at most ``limit`` bytes; anything else is an InputError.

    FIFOs, devices (/dev/zero) and sockets are refused without reading them (the
    file is opened non-blocking, so a FIFO without writer does not hang), a file
    over ``limit`` bytes without reading it whole.
    """
    path = Path(path)
    if "\0" in str(path):
        raise InputError(key_text(repr(str(path))), "(file)", "the path contains a NUL byte; expected a file path")
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_BINARY", 0))
    except FileNotFoundError:
        raise InputError(path, "(file)", "file not found") from None
    except IsADirectoryError:
        raise InputError(path, "(file)", "is a directory, expected a YAML file") from None
    except OSError as err:
        raise InputError(path, "(file)", f"cannot read: {err.strerror or err}") from None
    try:
        st = os.fstat(fd)
        if stat.S_ISDIR(st.st_mode):
            raise InputError(path, "(file)", "is a directory, expected a YAML file")
        if not stat.S_ISREG(st.st_mode):
            raise InputError(path, "(file)", f"is {_kind(st.st_mode)}, expected a regular YAML file")
        if st.st_size > limit:
            raise InputError(path, "(file)", f"is {st.st_size:,} bytes, expected at most {limit:,} bytes")
        chunks, size = [], 0
        while True:
            chunk = os.read(fd, 1 << 20)
            if not chunk:
                break
            size += len(chunk)
            if size > limit:  # grew while being read
                raise InputError(path, "(file)", f"is over {limit:,} bytes, expected at most {limit:,} bytes")
            chunks.append(chunk)
    except OSError as err:
        raise InputError(path, "(file)", f"cannot read: {err.strerror or err}") from None
    finally:
        os.close(fd)
    try:
        return b"".join(chunks).decode("utf-8")
    except UnicodeDecodeError as err:
        raise InputError(path, "(file)", f"cannot read: not UTF-8 text (byte {err.start})") from None


def _kind(mode):
    if stat.S_ISFIFO(mode):
        return "a FIFO (named pipe)"
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
        return "a device"
    if stat.S_ISSOCK(mode):
        return "a socket"
    return "not a regular file"


def load_yaml(path):
    """Read and parse a YAML file (:func:`read_text_file`, :func:`parse_yaml`); errors are InputErrors."""
    path = Path(path)
    return parse_yaml(read_text_file(path), file=path)


def _type_name(value):
    if value is None:
        return "nothing (null)"
    return {bool: "a boolean", int: "a number", float: "a number", str: "a string", list: "a list"}.get(
        type(value), "a mapping" if isinstance(value, dict) else type(value).__name__
    )


class Field:
    """A value read from a file, with its file, key path and line, and typed accessors.

    Every accessor raises :class:`InputError` naming file, key path and expectation.
    """

    def __init__(self, value, file, path="", line=None):
        self.value = value
        self.file = file
        self.path = path
        self.line = line

    # -- navigation ---------------------------------------------------------------
    def error(self, message, key=None):
        path = self.path if key is None else self._join(key)
        line = self.line
        if key is not None and isinstance(self.value, LineDict):
            line = self.value.lines.get(key, line)
        return InputError(self.file, path or "(top level)", message, line=line)

    def _join(self, key):
        if isinstance(key, int):
            return f"{self.path}[{key}]"
        return f"{self.path}.{key_text(key)}" if self.path else key_text(key)

    def mapping(self, allowed=None, required=(), hints=None):
        """Check this is a mapping with only ``allowed`` keys and all ``required`` ones.

        ``hints``: per required key a text appended to its "missing key" message (what
        the key is, an example).
        """
        if not isinstance(self.value, dict):
            raise self.error(f"expected a mapping, got {_type_name(self.value)}")
        if allowed is not None:
            for key in self.value:
                if key not in allowed:
                    import difflib  # only for an unknown key (not at import: ~1 ms of every start-up)

                    close = difflib.get_close_matches(key_text(key), [str(a) for a in allowed], n=1, cutoff=0.6)
                    hint = (
                        f"; did you mean '{close[0]}'?" if close else f"; expected one of: {', '.join(sorted(allowed))}"
                    )
                    raise self.error(f"unknown key '{key_text(key)}'{hint}", key=key)
        for key in required:
            if key not in self.value:
                text = f"missing key '{key}'" if not self.path else f"missing key '{key}' in '{self.path}'"
                hint = (hints or {}).get(key)
                raise self.error(f"{text}: {hint}" if hint else text)
        return self

    def has(self, key):
        return isinstance(self.value, dict) and key in self.value and self.value[key] is not None

    def __getitem__(self, key):
        if isinstance(key, int):
            line = self.line
            return Field(self.value[key], self.file, self._join(key), line)
        if not isinstance(self.value, dict):
            raise self.error(f"expected a mapping, got {_type_name(self.value)}")
        if key not in self.value:
            raise InputError(self.file, self._join(key), "missing key, required", line=self.line)
        line = self.value.lines.get(key, self.line) if isinstance(self.value, LineDict) else self.line
        return Field(self.value[key], self.file, self._join(key), line)

    def get(self, key, default=None):
        """The child field, or a field holding ``default`` when the key is absent."""
        if self.has(key):
            return self[key]
        return Field(default, self.file, self._join(key), self.line)

    # -- scalars ------------------------------------------------------------------
    def string(self):
        if not isinstance(self.value, str) or not self.value.strip():
            raise self.error(f"expected a non-empty string, got {_type_name(self.value)}")
        return self.value

    def number(self, minimum=None, maximum=None, strict_min=False):
        v = self.value
        if isinstance(v, bool) or not isinstance(v, int | float):
            raise self.error(f"expected a number, got {_type_name(v)} {show(v)}")
        v = float(v)
        if not math.isfinite(v):
            raise self.error(f"expected a finite number, got {v}")
        if minimum is not None and (v < minimum or (strict_min and v <= minimum)):
            rel = ">" if strict_min else ">="
            raise self.error(f"expected a number {rel} {minimum:g}, got {v:g}")
        if maximum is not None and v > maximum:
            raise self.error(f"expected a number <= {maximum:g}, got {v:g}")
        return v

    def integer(self, minimum=None, maximum=None):
        """A whole number; a float with no fractional part (``4.0``) counts as one."""
        v = self.value
        if isinstance(v, float) and math.isfinite(v) and v.is_integer():
            v = int(v)
        if isinstance(v, bool) or not isinstance(v, int):
            what = f"{show(v)}, which has a fractional part" if isinstance(v, float) else f"{_type_name(v)} {show(v)}"
            raise self.error(f"expected a whole number, got {what}")
        if minimum is not None and v < minimum:
            raise self.error(f"expected a whole number >= {minimum:,}, got {show(v)}")
        if maximum is not None and v > maximum:
            raise self.error(f"expected a whole number <= {maximum:,}, got {show(v)}")
        return v

    def boolean(self):
        if not isinstance(self.value, bool):
            raise self.error(f"expected true or false, got {_type_name(self.value)}")
        return self.value

    def list(self, length=None, min_length=None):
        v = self.value
        if not isinstance(v, list):
            want = f"a list of {length}" if length else "a list"
            raise self.error(f"expected {want}, got {_type_name(v)}")
        if length is not None and len(v) != length:
            raise self.error(f"expected a list of {length} values, got {len(v)}")
        if min_length is not None and len(v) < min_length:
            raise self.error(f"expected at least {min_length} entries, got {len(v)}")
        return [self[i] for i in range(len(v))]

    def vector(self, length, minimum=None, strict_min=False, maximum=None):
        """A list of ``length`` finite numbers."""
        return [f.number(minimum=minimum, strict_min=strict_min, maximum=maximum) for f in self.list(length=length)]

    def bounded(self, limit, what, unit):
        """A finite number with ``|x| <= limit``; the message names the plausible range and why."""
        v = self.number()
        if abs(v) > limit:
            raise self.error(f"expected {what} within ±{limit:g} {unit}, got {v:g}")
        return v

    def bounded_vector(self, length, limit, what, unit):
        """A list of ``length`` numbers, each within ``±limit`` (see :meth:`bounded`)."""
        return [f.bounded(limit, what, unit) for f in self.list(length=length)]
