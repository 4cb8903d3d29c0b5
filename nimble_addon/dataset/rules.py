"""Declared validation: a dataclass whose fields carry a rule, a default and a doc, and one
validator (``parse``) for every input that uses it: job files, ``render`` flags, ``--params``
files and render presets.

A field is declared with ``key(default, rule, doc)``; ``parse(cls, data, where)`` checks a
mapping against the declaration (unknown keys, required keys, each value by its rule, then
the class's ``check()`` for relations between keys) and returns an instance. Every problem is
a ``JobError`` whose message names the source, the key and what was expected.

Rules normalize as they check: numbers become ``float``/``int``, lists become tuples.
``rule.from_text(s)`` turns a command-line word into the value the rule then checks, so a
flag and a job key share one rule and one message.
"""

import math
from dataclasses import MISSING, field, fields

import numpy as np


class JobError(ValueError):
    """A job, flag, parameter file or preset is invalid; the message names the problem."""


class RuleError(JobError):
    """A value broke its rule (the validator adds where and which key)."""


def key(default=MISSING, rule=None, doc="", digest=True):
    """A declared field: ``default`` (MISSING = required), its ``rule``, a one-line ``doc``;
    ``digest=False`` for keys that do not change what a sample is (e.g. how many)."""
    meta = {"rule": rule, "doc": doc, "digest": digest}
    if default is MISSING:
        return field(metadata=meta)
    return field(default=default, metadata=meta)


def declared(cls):
    """The declared fields of ``cls`` (those with a rule), in declaration order."""
    return [f for f in fields(cls) if f.metadata.get("rule") is not None]


def rule_of(cls, name):
    for f in declared(cls):
        if f.name == name:
            return f.metadata["rule"]
    raise KeyError(name)


def default_of(cls, name):
    for f in declared(cls):
        if f.name == name:
            return None if f.default is MISSING else f.default
    raise KeyError(name)


#: Keys that earlier releases accepted, and what a job says instead.
REPLACED_KEYS = {
    "background_probability": "'background_kinds' (weights of 'hdri', 'photo' and 'user' "
                              "backgrounds, e.g. {\"hdri\": 1, \"user\": 3})",
}


def parse(cls, data, where="<dict>", context=None, text=False, spell=None, **extra):
    """Validate the mapping ``data`` against the declaration of ``cls`` -> ``cls(...)``.

    context: names available to rules that check them (e.g. ``{"presets": [...]}``);
    text: the values are command-line words (strings, or lists of them), converted by each
    rule's ``from_text`` first; spell: how messages name a key (default ``'key'``);
    extra: values of undeclared fields (e.g. ``source``). Raises JobError."""
    where = str(where)
    spell = spell or (lambda name: f"'{name}'")
    if not isinstance(data, dict):
        raise JobError(f"{where}: expected a table/object of keys, got {type(data).__name__}")
    spec = declared(cls)
    names = [f.name for f in spec]
    unknown = sorted(str(k) for k in data if k not in names)
    if unknown:
        hints = "".join(f"; {k!r} is replaced by {REPLACED_KEYS[k]}"
                        for k in unknown if k in REPLACED_KEYS)
        raise JobError(f"{where}: unknown key(s) {unknown}{hints}; known keys: {sorted(names)}")
    values = {}
    for f in spec:
        if f.name in data:
            value = data[f.name]
        elif f.default is MISSING:
            raise JobError(f"{where}: {spell(f.name)} is required ({f.metadata['doc']})")
        else:
            value = f.default
        rule = f.metadata["rule"]
        try:
            if text and f.name in data:
                value = rule.from_text(value)
            values[f.name] = rule(value, context or {})
        except RuleError as exc:
            raise JobError(f"{where}: {spell(f.name)}: {exc}") from None
    obj = cls(**values, **extra)
    check = getattr(obj, "check", None)
    if check is not None:
        try:
            check()
        except RuleError as exc:
            raise JobError(f"{where}: {exc}") from None
    return obj


def describe(value):
    """A short, safe repr for messages (huge integers and long strings are summarized)."""
    if isinstance(value, (int, np.integer)) and not isinstance(value, bool) \
            and abs(int(value)) >= 10 ** 30:
        digits = int(abs(int(value)).bit_length() * math.log10(2)) + 1
        return f"an integer of about {digits} digits"
    text = repr(value)
    return text if len(text) <= 80 else text[:60] + f"... ({len(text)} characters)"


def _number(value):
    """float(value) for a real number (not bool), inf for integers too large; else None."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        return None
    try:
        return float(value)
    except OverflowError:
        return math.copysign(math.inf, int(value))


def _text_to_number(text):
    if not isinstance(text, str):
        return text
    for conv in (int, float):
        try:
            return conv(text)
        except ValueError:
            continue
    return text


def _map_text(item, text):
    if isinstance(text, (list, tuple)):
        return [item.from_text(t) for t in text]
    return item.from_text(text)


def _fmt(x):
    return f"{x:g}" if isinstance(x, float) else str(x)


class Rule:
    """Base rule: ``rule(value, context) -> normalized value`` or RuleError."""

    text = "a value"

    def __call__(self, value, context):
        raise NotImplementedError

    def fail(self, value, why=None):
        raise RuleError(why or f"expected {self.text}, got {describe(value)}")

    def from_text(self, text):
        return text


class Int(Rule):
    def __init__(self, lo, hi):
        self.lo, self.hi = lo, hi
        self.text = f"an integer in {lo}..{hi}"

    def __call__(self, value, context):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) \
                or not self.lo <= value <= self.hi:
            self.fail(value)
        return int(value)

    def from_text(self, text):
        return _text_to_number(text)


class Float(Rule):
    def __init__(self, lo, hi):
        self.lo, self.hi = lo, hi
        self.text = f"a number in [{_fmt(lo)}, {_fmt(hi)}]"

    def __call__(self, value, context):
        x = _number(value)
        if x is None or not math.isfinite(x) or not self.lo <= x <= self.hi:
            self.fail(value)
        return x

    def from_text(self, text):
        return _text_to_number(text)


class Range(Rule):
    """``[min, max]`` (or one number for both) within [lo, hi] -> (min, max)."""

    def __init__(self, lo, hi):
        self.item = Float(lo, hi)
        self.text = f"[min, max] numbers in [{_fmt(lo)}, {_fmt(hi)}]"

    def __call__(self, value, context):
        if _number(value) is not None:
            value = [value, value]
        if not isinstance(value, (list, tuple)) or len(value) != 2:
            self.fail(value)
        try:
            a, b = (self.item(v, context) for v in value)
        except RuleError:
            self.fail(value)
        if a > b:
            self.fail(value, f"min {a:g} is larger than max {b:g}")
        return (a, b)

    def from_text(self, text):
        return _map_text(self.item, text)


class Size(Rule):
    """``[W, H]`` integers -> (W, H)."""

    def __init__(self, lo, hi):
        self.item = Int(lo, hi)
        self.text = f"[W, H] integers in {lo}..{hi}"

    def __call__(self, value, context):
        if not isinstance(value, (list, tuple)) or len(value) != 2:
            self.fail(value)
        try:
            return tuple(self.item(v, context) for v in value)
        except RuleError:
            self.fail(value)

    def from_text(self, text):
        return _map_text(self.item, text)


class Vector(Rule):
    """Up to ``n`` numbers in [lo, hi] -> a tuple of ``n`` floats (zero-padded)."""

    def __init__(self, n, lo, hi):
        self.n, self.item = n, Float(lo, hi)
        self.text = f"up to {n} numbers in [{_fmt(lo)}, {_fmt(hi)}]"

    def __call__(self, value, context):
        if isinstance(value, np.ndarray):
            value = value.ravel().tolist()
        if not isinstance(value, (list, tuple)) or len(value) > self.n:
            self.fail(value)
        out = [0.0] * self.n
        for i, v in enumerate(value):
            try:
                out[i] = self.item(v, context)
            except RuleError:
                self.fail(value, f"expected {self.text}; item {i} is {describe(v)}")
        return tuple(out)

    def from_text(self, text):
        return _map_text(self.item, text)


class Bool(Rule):
    text = "true or false"

    def __call__(self, value, context):
        if not isinstance(value, (bool, np.bool_)):
            self.fail(value)
        return bool(value)


class Choice(Rule):
    def __init__(self, options):
        self.options = tuple(options)
        self.text = "one of " + ", ".join(map(repr, self.options))

    def __call__(self, value, context):
        if not isinstance(value, str) or value not in self.options:
            self.fail(value)
        return value


class Subset(Rule):
    """A list of distinct items of ``options`` (duplicates dropped, order kept) -> tuple."""

    def __init__(self, options, nonempty=False, label="item"):
        self.options, self.nonempty, self.label = tuple(options), nonempty, label
        self.text = ("a non-empty" if nonempty else "a") + " list of " + \
            ", ".join(map(repr, self.options))

    def __call__(self, value, context):
        if not isinstance(value, (list, tuple)) or (self.nonempty and not value) \
                or not all(isinstance(v, str) for v in value):
            self.fail(value)
        bad = [v for v in value if v not in self.options]
        if bad:
            self.fail(value, f"unknown {self.label}(s) {bad}; available: {list(self.options)}")
        return tuple(dict.fromkeys(value))


class Name(Rule):
    """A name among ``context[kind]`` (when the context lists them)."""

    def __init__(self, kind, label):
        self.kind, self.label = kind, label
        self.text = f"a {label} name"

    def __call__(self, value, context):
        if not isinstance(value, str) or not value:
            self.fail(value)
        names = context.get(self.kind)
        if names is not None and value not in names:
            self.fail(value, f"unknown {self.label} {value!r}; available: {sorted(names)}")
        return value


class NamesOrAll(Rule):
    """``"all"``, a name or a list of names among ``context[kind]`` -> "all" or a tuple."""

    def __init__(self, kind, label):
        self.kind, self.label = kind, label
        self.text = f'"all" or a list of {label} names'

    def __call__(self, value, context):
        if value == "all":
            return "all"
        if isinstance(value, str):
            value = [value]
        if not isinstance(value, (list, tuple)) or not value \
                or not all(isinstance(v, str) and v for v in value):
            self.fail(value)
        names = context.get(self.kind)
        bad = [v for v in value if names is not None and v not in names]
        if bad:
            self.fail(value, f"unknown {self.label}(s) {bad}; available: {sorted(names)}")
        return tuple(dict.fromkeys(value))


class Text(Rule):
    """A string of at most ``max_bytes`` UTF-8 bytes without control characters; ``forbid``:
    further characters refused; ``no_leading_dot``: may not start with '.'."""

    def __init__(self, max_bytes, forbid="", no_leading_dot=False, what="a string"):
        self.max_bytes, self.forbid, self.no_leading_dot = max_bytes, forbid, no_leading_dot
        extra = f" and none of {' '.join(forbid)}" if forbid else ""
        dot = ", not starting with '.'" if no_leading_dot else ""
        self.text = f"{what} of at most {max_bytes} bytes without control characters{extra}{dot}"

    def __call__(self, value, context):
        if not isinstance(value, str):
            self.fail(value)
        try:
            size = len(value.encode("utf-8"))
        except UnicodeEncodeError:
            self.fail(value)
        if size > self.max_bytes or any(ord(c) < 32 or ord(c) == 127 for c in value) \
                or any(c in self.forbid for c in value) \
                or (self.no_leading_dot and value.startswith(".")):
            self.fail(value)
        return value


class Optional(Rule):
    """None, or a value of ``rule``."""

    def __init__(self, rule):
        self.rule = rule
        self.text = f"{rule.text} (or null)"

    def __call__(self, value, context):
        return None if value is None else self.rule(value, context)

    def from_text(self, text):
        return self.rule.from_text(text)


class Scalar(Rule):
    """A JSON scalar: a string, true/false, or a finite number (an integer within 64 bits)."""

    text = "a string, true/false or a finite number"

    def __call__(self, value, context):
        if isinstance(value, (str, bool)):
            return value
        if isinstance(value, int) and abs(value) < 2 ** 63:
            return value
        if isinstance(value, float) and math.isfinite(value):
            return value
        self.fail(value)


class Table(Rule):
    """A mapping of settings: keys in ``rules`` by their rule, any other key by ``other``
    (None: other keys refused)."""

    def __init__(self, rules=None, other=Scalar()):
        self.rules, self.other = dict(rules or {}), other
        self.text = "a table of settings"

    def __call__(self, value, context):
        if not isinstance(value, dict):
            self.fail(value)
        out = {}
        for k, v in value.items():
            rule = self.rules.get(k, self.other)
            if rule is None or not isinstance(k, str):
                self.fail(value, f"unknown setting {k!r}")
            try:
                out[k] = rule(v, context)
            except RuleError as exc:
                raise RuleError(f"{k}: {exc}") from None
        return out


class Folders(Rule):
    """A folder path or a list of them, each an existing folder -> tuple of absolute paths."""

    text = "a list of existing folders"

    def __call__(self, value, context):
        from pathlib import Path

        if isinstance(value, str):
            value = [value]
        if not isinstance(value, (list, tuple)) or not all(isinstance(v, str) and v
                                                           for v in value):
            self.fail(value)
        out = []
        for v in value:
            p = Path(v).expanduser()
            if not p.is_dir():
                self.fail(value, f"{v!r} is not a folder")
            out.append(str(p.resolve()))
        return tuple(dict.fromkeys(out))


class Settings(Rule):
    """A partial table of named settings, each by its rule (other keys refused) -> dict of the
    given settings only (the caller merges it over its defaults). ``allow_off``: ``false``
    switches the feature off (-> False) and ``true`` means all defaults (-> {})."""

    def __init__(self, rules, allow_off=False):
        self.rules, self.allow_off = dict(rules), allow_off
        names = ", ".join(sorted(self.rules))
        self.text = f"a table of {names}" + (" (or true/false)" if allow_off else "")

    def __call__(self, value, context):
        if self.allow_off and isinstance(value, (bool, np.bool_)):
            return {} if value else False
        if not isinstance(value, dict):
            self.fail(value)
        out = {}
        for k, v in value.items():
            rule = self.rules.get(k)
            if rule is None:
                self.fail(value, f"unknown setting {k!r}; known: {sorted(self.rules)}")
            try:
                out[k] = rule(v, context)
            except RuleError as exc:
                raise RuleError(f"{k}: {exc}") from None
        return out

    def from_text(self, text):
        """A command-line word: the table as JSON (strict: no NaN or Infinity)."""
        if not isinstance(text, str):
            return text
        import json

        def refuse(name):
            raise ValueError(f"{name} is not a JSON number")

        try:
            return json.loads(text, parse_constant=refuse)
        except (ValueError, RecursionError):
            if self.allow_off and text.strip().lower() in ("true", "false"):
                return text.strip().lower() == "true"
            self.fail(text, f"expected {self.text} as JSON, got {describe(text)}")
