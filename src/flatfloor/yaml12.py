"""YAML read safely: the config files, ``--set`` values and mission files.

- Regular files only (a FIFO or a device such as ``/dev/zero`` is refused before it is read),
  at most :data:`MAX_BYTES`.
- UTF-8 (with or without a byte-order mark); anything else is a one-line error.
- The YAML 1.2 core schema: ``1e308`` is a float, ``1:30`` and ``0777``-style octal or
  ``yes``/``on`` are not the YAML 1.1 numbers and booleans (``1:30`` and ``yes`` stay strings,
  ``012`` is 12, ``0o12`` is 10); timestamps stay strings.
- A key given twice in one mapping is an error (not "the later wins").
- Aliases are allowed, but the document, aliases expanded, may hold at most
  :data:`MAX_NODES` nodes and nest at most :data:`MAX_DEPTH` deep (an "alias bomb" of a few
  hundred bytes is refused at once).

Every error is a :class:`~flatfloor.errors.ConfigError` naming the source (and the line).
"""

from __future__ import annotations

import codecs
import math
import os
import re
import stat
from pathlib import Path
from typing import Any

import yaml

from flatfloor.errors import ConfigError

MAX_BYTES = 1 << 20
"""The largest YAML file read [bytes] (configs are a few kB)."""

MAX_NODES = 100_000
"""The most nodes a document may hold with its aliases expanded."""

MAX_DEPTH = 100
"""The deepest nesting of collections in a document."""

# the resolvers match at the start only: every pattern is anchored at the end (\Z)
_FLOAT = re.compile(
    r"(?:[-+]?(?:\.[0-9]+|[0-9]+(?:\.[0-9]*)?)(?:[eE][-+]?[0-9]+)?"
    r"|[-+]?\.(?:inf|Inf|INF)|\.(?:nan|NaN|NAN))\Z"
)
_INT = re.compile(r"(?:[-+]?[0-9]+|0o[0-7]+|0x[0-9a-fA-F]+)\Z")


class _Loader(yaml.SafeLoader):
    """PyYAML's safe loader with the YAML 1.2 core schema's implicit types and no
    duplicate keys."""

    yaml_implicit_resolvers: dict[str, list[tuple[str, re.Pattern[str]]]] = {}

    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict[Any, Any]:
        seen: dict[Any, yaml.Node] = {}
        for key_node, _ in node.value:
            if key_node.tag == "tag:yaml.org,2002:merge":
                continue
            key = self.construct_object(key_node, deep=True)
            try:
                hash(key)
            except TypeError:
                continue  # PyYAML's own error, with its mark, follows
            if key in seen:
                raise yaml.constructor.ConstructorError(
                    None, None, f"duplicate key {key!r} (first on line "
                    f"{seen[key].start_mark.line + 1})", key_node.start_mark)
            seen[key] = key_node
        return super().construct_mapping(node, deep=deep)

    def construct_core_int(self, node: yaml.ScalarNode) -> int:
        text = str(self.construct_scalar(node))
        if text.startswith("0o"):
            return int(text[2:], 8)
        if text.startswith("0x"):
            return int(text[2:], 16)
        return int(text, 10)

    def construct_core_float(self, node: yaml.ScalarNode) -> float:
        text = str(self.construct_scalar(node))
        low = text.lower()
        if low.endswith(".inf"):
            return -math.inf if low.startswith("-") else math.inf
        if low == ".nan":
            return math.nan
        return float(text)

    def construct_core_bool(self, node: yaml.ScalarNode) -> bool:
        return str(self.construct_scalar(node)).lower() == "true"


_Loader.add_implicit_resolver("tag:yaml.org,2002:null", re.compile(r"(?:~|null|Null|NULL|)\Z"),
                              ["~", "n", "N", ""])
_Loader.add_implicit_resolver("tag:yaml.org,2002:bool",
                              re.compile(r"(?:true|True|TRUE|false|False|FALSE)\Z"), list("tTfF"))
_Loader.add_implicit_resolver("tag:yaml.org,2002:int", _INT, list("-+0123456789"))
_Loader.add_implicit_resolver("tag:yaml.org,2002:float", _FLOAT, list("-+0123456789."))
_Loader.add_implicit_resolver("tag:yaml.org,2002:merge", re.compile(r"<<\Z"), ["<"])
_Loader.add_constructor("tag:yaml.org,2002:int", _Loader.construct_core_int)
_Loader.add_constructor("tag:yaml.org,2002:float", _Loader.construct_core_float)
_Loader.add_constructor("tag:yaml.org,2002:bool", _Loader.construct_core_bool)


def _check_size(root: yaml.Node, source: str) -> None:
    """Refuse a document whose aliases expand to more than MAX_NODES nodes, that nests
    deeper than MAX_DEPTH, or that holds itself."""
    sizes: dict[int, int] = {}
    active: set[int] = set()
    # iterative post-order walk over the node graph (aliases are shared node objects)
    stack: list[tuple[yaml.Node, int, bool]] = [(root, 1, False)]
    while stack:
        node, depth, done = stack.pop()
        key = id(node)
        if done:
            active.discard(key)
            children = _children(node)
            total = 1 + sum(sizes[id(c)] for c in children)
            sizes[key] = total
            if total > MAX_NODES:
                raise ConfigError(
                    f"{source}: more than {MAX_NODES} values once its aliases are expanded "
                    "(aliases that multiply: refused)")
            continue
        if key in sizes:
            continue
        if key in active:
            raise ConfigError(f"{source}: an alias refers to a collection that holds it")
        if depth > MAX_DEPTH:
            raise ConfigError(f"{source}: nested more than {MAX_DEPTH} levels deep")
        active.add(key)
        stack.append((node, depth, True))
        for child in _children(node):
            if id(child) not in sizes:
                stack.append((child, depth + 1, False))


def _children(node: yaml.Node) -> list[yaml.Node]:
    if isinstance(node, yaml.SequenceNode):
        return list(node.value)
    if isinstance(node, yaml.MappingNode):
        return [n for pair in node.value for n in pair]
    return []


def _error(e: yaml.YAMLError, source: str) -> ConfigError:
    if isinstance(e, yaml.reader.ReaderError):
        return ConfigError(f"{source}: holds the character {e.character:#06x}, which YAML does "
                           "not allow")
    mark = getattr(e, "problem_mark", None)
    where = f" line {mark.line + 1}" if mark is not None else ""
    problem = getattr(e, "problem", None) or "invalid YAML"
    return ConfigError(f"{source}{where}: {problem}")


def loads(text: str, source: str) -> Any:
    """Parse one YAML document (see the module's docstring); ``source`` names it in errors.

    Raises
    ------
    ConfigError : invalid YAML, a duplicate key, a document too large once expanded.
    """
    try:
        loader = _Loader(text)
    except yaml.YAMLError as e:  # the reader checks the characters first
        raise _error(e, source) from None
    try:
        try:
            node = loader.get_single_node()
            if node is None:
                return None
            _check_size(node, source)
            return loader.construct_document(node)
        except yaml.YAMLError as e:
            raise _error(e, source) from None
        except RecursionError:
            raise ConfigError(f"{source}: nested too deeply") from None
        except (ValueError, OverflowError) as e:  # a number the constructors cannot take
            raise ConfigError(f"{source}: {e}") from None
    finally:
        loader.dispose()


def read_text(path: str | Path, what: str = "config") -> str:
    """The text of the YAML file ``path``: a regular file of at most MAX_BYTES, UTF-8.

    Raises
    ------
    ConfigError : naming the file and what is wrong (cannot be read, not a regular file,
        too large, not UTF-8).
    """
    path = Path(path)
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except OSError as e:
        raise ConfigError(f"{path}: cannot read {what} ({e.strerror or e})") from None
    try:
        info = os.fstat(fd)
        if not stat.S_ISREG(info.st_mode):
            raise ConfigError(f"{path}: not a regular file (a {what} must be a file)")
        if info.st_size > MAX_BYTES:
            raise ConfigError(f"{path}: is {info.st_size} bytes; a {what} file may hold at "
                              f"most {MAX_BYTES} bytes")
        data = b""
        while len(data) <= MAX_BYTES:
            chunk = os.read(fd, MAX_BYTES + 1 - len(data))
            if not chunk:
                break
            data += chunk
    except OSError as e:
        raise ConfigError(f"{path}: cannot read {what} ({e.strerror or e})") from None
    finally:
        os.close(fd)
    if len(data) > MAX_BYTES:
        raise ConfigError(f"{path}: a {what} file may hold at most {MAX_BYTES} bytes")
    return decode(data, str(path))


def decode(data: bytes, source: str) -> str:
    """UTF-8 bytes (a byte-order mark allowed) as text; a one-line error otherwise."""
    if data.startswith((codecs.BOM_UTF16_LE, codecs.BOM_UTF16_BE, codecs.BOM_UTF32_LE,
                        codecs.BOM_UTF32_BE)):
        raise ConfigError(f"{source}: is UTF-16 or UTF-32 text; save it as UTF-8")
    if b"\0" in data:
        raise ConfigError(f"{source}: holds NUL bytes: not a text file")
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        raise ConfigError(f"{source}: is not UTF-8 text (byte {e.start} is {data[e.start]:#04x})"
                          ) from None


def load_file(path: str | Path, what: str = "config") -> Any:
    """:func:`read_text` then :func:`loads` (source: the path)."""
    return loads(read_text(path, what), str(path))
