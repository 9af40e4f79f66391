"""The one reader of every YAML text spatialpend is given: config files, their ``extends``, sweep
specs, their ``base_config``, and ``--set`` values.

A file is read only if it is a regular file of at most :data:`MAX_YAML_BYTES` in UTF-8; a document
may grow by at most :data:`MAX_ALIAS_EXPANSION` values through its aliases (an alias bomb is refused
before anything expands it), a
mapping may not name a key twice (YAML keeps the last silently), and an integer may not have more
digits than Python converts. Every failure is a one-line :class:`~config.ConfigError` that
quotes at most :data:`EXCERPT_CHARS` characters of the input.
"""

from __future__ import annotations

import os
import stat
import sys
from pathlib import Path
from typing import Any

import yaml

from . import ConfigError

MAX_YAML_BYTES = 1 << 20    # 1 MiB: the shipped configs are a few kB
MAX_ALIAS_EXPANSION = 10_000  # values aliases may add to a document (a "billion laughs" adds 1e9)
EXCERPT_CHARS = 60


def excerpt(value: Any, limit: int = EXCERPT_CHARS) -> str:
    """``repr(value)``, cut to about ``limit`` characters (messages never echo a whole input)."""
    try:
        shown = repr(value)
    except ValueError:                    # an int of more digits than Python converts
        return f"<an integer of about {value.bit_length() * 0.30103:.0f} digits>"
    if len(shown) <= limit:
        return shown
    size = f" ({len(value)} characters)" if isinstance(value, str) else ""
    return f"{shown[:limit]}...{size}"


def shortened(text: str, limit: int = EXCERPT_CHARS) -> str:
    """``text`` as it is, or its first ``limit`` characters and a note of its length."""
    return text if len(text) <= limit else f"{text[:limit]}... ({len(text)} characters)"


class _Loader(yaml.SafeLoader):
    """SafeLoader with a budget on what aliases add and duplicate keys refused."""

    def compose_document(self):
        node = super().compose_document()
        sizes: dict[int, int] = {}
        if node is not None and _expanded_size(node, sizes) > MAX_ALIAS_EXPANSION + _distinct_size(node, set()):
            under = _expanding_key(node, sizes)
            where = f" (under {excerpt('.'.join(under))})" if under else ""
            raise yaml.YAMLError(f"aliases (*name) expand it beyond {MAX_ALIAS_EXPANSION} values{where}; write the "
                                 "values out")
        return node

    def construct_mapping(self, node, deep=False):
        if isinstance(node, yaml.MappingNode):
            seen = set()
            for key_node, _ in node.value:
                key = key_node.value if isinstance(key_node, yaml.ScalarNode) else None
                if key is not None and key != "<<":
                    if key in seen:
                        line = key_node.start_mark.line + 1
                        raise yaml.YAMLError(f"key {excerpt(key)} appears twice in one mapping (again at line {line})")
                    seen.add(key)
        return super().construct_mapping(node, deep)


def _children(node) -> list:
    if isinstance(node, yaml.SequenceNode):
        return node.value
    if isinstance(node, yaml.MappingNode):
        return [item for pair in node.value for item in pair]
    return []


def _expanded_size(node, sizes: dict[int, int]) -> int:
    """Values in ``node`` with every alias written out (each shared node counted once per use)."""
    if id(node) not in sizes:
        sizes[id(node)] = 1 + sum(_expanded_size(child, sizes) for child in _children(node))
    return sizes[id(node)]


def _expanding_key(node, sizes: dict[int, int], path: tuple[str, ...] = ()) -> tuple[str, ...]:
    """The keys down to the deepest mapping key whose value alone expands beyond the budget (the first
    such in the document), where the aliases sit; () if no single key's value does."""
    if isinstance(node, yaml.MappingNode):
        for key_node, value in node.value:
            if isinstance(key_node, yaml.ScalarNode) and sizes[id(value)] > MAX_ALIAS_EXPANSION:
                return _expanding_key(value, sizes, (*path, str(key_node.value)))
    return path


def _distinct_size(node, seen: set[int]) -> int:
    """Values in ``node`` as written (each shared node counted once)."""
    if id(node) in seen:
        return 0
    seen.add(id(node))
    return 1 + sum(_distinct_size(child, seen) for child in _children(node))


def parse_yaml(text: str, source: str) -> Any:
    """The value of YAML ``text``; ``source`` names it in the one-line error."""
    try:
        return yaml.load(text, Loader=_Loader)  # noqa: S506 (a SafeLoader)
    except yaml.reader.ReaderError as exc:
        code = ord(exc.character) if isinstance(exc.character, str) else exc.character
        raise ConfigError(f"{source}: unacceptable character #x{code:04x} at position {exc.position}: "
                          "YAML text holds no control characters") from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(exc, "problem", None) or (str(exc) if type(exc) is yaml.YAMLError else "cannot be parsed")
        raise ConfigError(f"{source}: malformed YAML{where}: {problem}") from None
    except ValueError:                    # an integer of more digits than Python converts
        raise ConfigError(f"{source}: a number of more than {sys.get_int_max_str_digits()} digits") from None
    except RecursionError:
        raise ConfigError(f"{source}: nested too deeply") from None


def read_yaml_file(path: Path | str, shown: str, what: str = "config file") -> Any:
    """The value of the YAML file ``path`` (``shown`` names it in messages, ``what`` says what it should be):
    :func:`read_regular_file` within MAX_YAML_BYTES, decoded as UTF-8 and parsed by :func:`parse_yaml`."""
    return parse_yaml(read_text_file(path, shown, what, MAX_YAML_BYTES, "YAML text"), shown)


def read_text_file(path: Path | str, shown: str, what: str, max_bytes: int, kind: str) -> str:
    """:func:`read_regular_file` decoded as UTF-8 (ConfigError naming ``kind``, the text expected, if it is not)."""
    data = read_regular_file(path, shown, what, max_bytes)
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{shown}: not UTF-8 text (byte 0x{data[exc.start]:02x} at offset {exc.start}); "
                          f"a {what} is {kind}") from None


def read_regular_file(path: Path | str, shown: str, what: str, max_bytes: int) -> bytes:
    """The bytes of ``path`` (``shown`` names it in messages, ``what`` says what it should be), opened
    without blocking (a FIFO does not hang) and read only if it is a regular file of at most ``max_bytes``."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC)
    except FileNotFoundError:
        raise ConfigError(f"{shown}: {what} not found") from None
    except OSError as exc:
        raise ConfigError(f"{shown}: cannot read the {what} ({exc.strerror})") from None
    try:
        info = os.fstat(fd)
        if stat.S_ISDIR(info.st_mode):
            raise ConfigError(f"{shown}: is a directory, not a {what}")
        if not stat.S_ISREG(info.st_mode):
            raise ConfigError(f"{shown}: not a regular file; a {what} must be one")
        if info.st_size > max_bytes:
            raise ConfigError(f"{shown}: {info.st_size / 2**20:.3g} MiB; a {what} may hold at most "
                              f"{max_bytes // 2**20} MiB")
        with os.fdopen(os.dup(fd), "rb") as stream:
            data = stream.read(max_bytes + 1)
    finally:
        os.close(fd)
    if len(data) > max_bytes:       # grew while we read it
        raise ConfigError(f"{shown}: a {what} may hold at most {max_bytes // 2**20} MiB")
    return data
